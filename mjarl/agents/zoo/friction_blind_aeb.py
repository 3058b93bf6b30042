"""A friction-blind emergency brake (`friction_blind_aeb`): planned for a dry road on every road. See docs/zoo.md."""

from __future__ import annotations

import dataclasses

import numpy as np

from mjarl.agents.zoo.common import G_MPS2, check_rows, positive
from mjarl.agents.zoo.registry import register
from mjarl.sim.core import Observation
from mjarl.sim.rows import grow_rows


@register("friction_blind_aeb", "comfort ACC + emergency brake that fires at the last moment for a dry road (mu 1)")
@dataclasses.dataclass
class FrictionBlindAEB:
    """A comfort ACC with an autonomous emergency brake (AEB) that plans its braking as if the road were
    dry, mu = 1, because it has no way to know the road friction (it never reads `obs.friction`).

    ACC: the reference headway law a = k_gap (x_rel - h v_f) + k_speed v_rel, limited to a comfort
    deceleration of 2.5 m/s^2 (0.25 g) and 2 m/s^2 of acceleration.
    AEB: the deceleration needed to stop closing in before the gap shrinks to `margin_m`, assuming the lead
    keeps its present deceleration, a_req = max(-a_lead, 0) + v_close^2 / (2 (x_rel - margin)). It fires
    at the last moment a dry road allows, when a_req reaches the planned emergency deceleration
    a_plan = eta mu_assumed g = 0.8 x 1.0 x 9.81 = 7.85 m/s^2, then brakes fully (9 m/s^2) until the
    closing speed is gone (a latch per world).

    Weakness: on a wet or icy road (mu 0.4 gives about 3.9 m/s^2) the brake fires as late as on a dry road
    and gets half the deceleration it planned for: a lead braking hard after a slow approach is hit.
    The comfort ACC leaves hard braking to the AEB, as production systems do.

    Why realistic: AEB is tuned to intervene as late as possible to avoid false activations, from a
    braking capability set for dry asphalt; production systems do not measure tyre-road friction, and
    Euro NCAP's AEB car-to-car tests are run on dry roads only (Euro NCAP AEB C2C test protocol). ACC
    braking is limited to about 0.2-0.3 g (Continental ACC description; ISO 15622 allows 3.5 m/s^2).
    """

    headway_s: float = 2.0
    """Target time headway h of the ACC, s."""
    gap_gain_per_s2: float = 0.2
    """ACC k_gap, 1/s^2 (the reference law's)."""
    speed_gain_per_s: float = 0.8
    """ACC k_speed, 1/s (the reference law's)."""
    acc_max_decel_mps2: float = 2.5
    """Largest ACC (comfort) deceleration, m/s^2."""
    acc_max_accel_mps2: float = 2.0
    """Largest ACC acceleration, m/s^2."""
    assumed_friction: float = 1.0
    """Road friction the AEB plans with (dry asphalt); never the real one."""
    brake_efficiency: float = 0.8
    """eta: the share of mu g the AEB plans to achieve."""
    margin_m: float = 2.0
    """Gap the AEB aims to keep, m."""
    emergency_decel_mps2: float = 9.0
    """Deceleration the AEB asks for once it fires, m/s^2."""
    name: str = "friction_blind_aeb"

    def __post_init__(self) -> None:
        positive(self, *(f.name for f in dataclasses.fields(self) if f.name != "name"))
        self.planned_decel_mps2 = self.brake_efficiency * self.assumed_friction * G_MPS2
        self._braking = np.zeros(0, dtype=bool)

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """New episodes in `rows`: the emergency brake is released."""
        rows = np.asarray(rows, dtype=np.int64)
        self._braking = grow_rows(self._braking, rows, False)
        self._braking[rows] = False

    def required_decel_mps2(self, obs: Observation) -> np.ndarray:
        """a_req of the class docstring: friction-free kinematics of the observed gap and speeds."""
        closing = np.maximum(-obs.relative_speed_mps, 0.0)
        room = np.maximum(obs.gap_m - self.margin_m, 0.05)
        return np.maximum(-obs.lead_accel_mps2, 0.0) + closing**2 / (2.0 * room)

    def act(self, obs: Observation) -> np.ndarray:
        """Desired accelerations, m/s^2."""
        n = len(obs.gap_m)
        check_rows(len(self._braking), n, self.name)
        acc = (
            self.gap_gain_per_s2 * (obs.gap_m - self.headway_s * obs.follower_speed_mps)
            + self.speed_gain_per_s * obs.relative_speed_mps
        )
        acc = np.clip(acc, -self.acc_max_decel_mps2, self.acc_max_accel_mps2)
        closing = obs.relative_speed_mps < 0.0
        braking = (self._braking[:n] | (self.required_decel_mps2(obs) >= self.planned_decel_mps2)) & closing
        self._braking[:n] = braking
        return np.where(braking, -self.emergency_decel_mps2, acc)

    def state_dict(self) -> dict:
        """Which worlds' emergency brake is engaged."""
        return {"braking": self._braking.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()`."""
        self._braking = np.array(state["braking"], dtype=bool)
