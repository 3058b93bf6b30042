"""The paper's IL flaw (`il_flaw`): a headway law that ignores the closing speed beyond 2 s. See docs/zoo.md."""

from __future__ import annotations

import dataclasses

import numpy as np

from mjarl.agents.zoo.common import positive
from mjarl.agents.zoo.registry import register
from mjarl.sim.core import Observation


@register("il_flaw", "the paper's IL flaw: accelerates while t_h > 2 s even when the lead brakes and closes fast")
@dataclasses.dataclass
class ILFlawFollower:
    """The flaw the paper found in its IL follower (Kuutti, Fallah, Bowden, ICRA 2020, Section V): it
    "continues to accelerate when t_h > 2 s, trying to reach the target t_h of 2 s, even if the lead
    vehicle is decelerating and there is a large relative velocity difference between the vehicles".

    Law: while t_h > h it chases the target headway, a = min(k_headway (t_h - h), a_max), and ignores the
    relative speed entirely (k_headway = 1 m/s^2 per s of excess headway: full 2 m/s^2 from t_h = 4 s on,
    a gentle gap-closing response); at t_h <= h it is the reference headway
    law a = k_gap (x_rel - h v_f) + k_speed v_rel (braking up to 9 m/s^2, no kinematic emergency brake).

    Weakness: a lead that first pulls away (t_h > 2 s, the follower speeds up) and then brakes hard meets
    a follower that is still accelerating and arrives at t_h = 2 s with a large closing speed; on a
    slippery road the remaining braking distance is not enough.

    Why realistic: this is what behaviour cloning learns from demonstrations in which a large headway
    almost always comes with an opening or steady gap (Section V and Fig. 4 of the paper); the
    relative-speed input is underused because it rarely matters in the data. The paper's adversary found
    486.6 collisions per 2500 episodes against such a network in [17, 30] m/s (Table II).
    """

    headway_s: float = 2.0
    """Target time headway h, s (the paper's 2 s)."""
    headway_gain_mps3: float = 1.0
    """k_headway: acceleration asked per second of headway above h while t_h > h, m/s^2 per s."""
    gap_gain_per_s2: float = 0.2
    """k_gap, 1/s^2, used only at t_h <= h (the reference law's)."""
    speed_gain_per_s: float = 0.8
    """k_speed, 1/s, used only at t_h <= h (the reference law's)."""
    max_accel_mps2: float = 2.0
    """Largest acceleration it asks for, m/s^2."""
    max_brake_mps2: float = 9.0
    """Largest deceleration it asks for, m/s^2 (the task's follower limit)."""
    name: str = "il_flaw"

    def __post_init__(self) -> None:
        positive(self, *(f.name for f in dataclasses.fields(self) if f.name != "name"))

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Stateless: nothing to reset."""

    def act(self, obs: Observation) -> np.ndarray:
        """Desired accelerations, m/s^2."""
        spacing_error = obs.gap_m - self.headway_s * obs.follower_speed_mps
        far = obs.headway_s > self.headway_s
        # the flaw: beyond the target headway the closing speed plays no part
        chase = self.headway_gain_mps3 * (obs.headway_s - self.headway_s)
        track = self.gap_gain_per_s2 * spacing_error + self.speed_gain_per_s * obs.relative_speed_mps
        return np.clip(np.where(far, chase, track), -self.max_brake_mps2, self.max_accel_mps2)
