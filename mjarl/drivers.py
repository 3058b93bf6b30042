"""Built-in drivers for the car the agent does not drive: a reference follower and a scripted lead.

A driver is batched: `reset(rows, rngs)` starts new episodes in the worlds `rows`, each with its own
generator, and `act(obs)` returns the desired acceleration in m/s^2 for every world, shape (N,). The
longitudinal controller and the task's limits apply to whatever a driver asks for.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjarl.core import Observation


@dataclasses.dataclass
class ReferenceFollower:
    """A constant-time-headway controller with a kinematic emergency brake, the stand-in follower.

    a = k_gap (x_rel - h v_f) + k_speed v_rel, and while closing in, at least the deceleration that
    stops the closing speed within the gap less a safety margin, v_rel^2 / (2 (x_rel - margin)).
    The paper's followers are DNNs (a later issue); this one is documented, simple and deliberately
    not perfect: its braking is limited by the task's follower acceleration range and by the tyres.
    """

    headway_s: float = 2.0
    """Target time headway h, s."""
    gap_gain_per_s2: float = 0.2
    """k_gap, 1/s^2."""
    speed_gain_per_s: float = 0.8
    """k_speed, 1/s."""
    margin_m: float = 2.0
    """Gap the emergency brake aims to keep, m."""
    emergency_brake: bool = True
    """Whether the kinematic emergency brake is on."""
    max_brake_mps2: float = 9.0
    """Largest deceleration it asks for, m/s^2."""
    name: str = "reference"

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Stateless: nothing to reset."""

    def act(self, obs: Observation) -> np.ndarray:
        """Desired follower acceleration for every world, m/s^2."""
        spacing_error = obs.gap_m - self.headway_s * obs.follower_speed_mps
        accel = self.gap_gain_per_s2 * spacing_error + self.speed_gain_per_s * obs.relative_speed_mps
        if self.emergency_brake:
            closing = np.maximum(-obs.relative_speed_mps, 0.0)
            room = np.maximum(obs.gap_m - self.margin_m, 0.1)
            accel = np.minimum(accel, np.where(closing > 0, -(closing**2) / (2.0 * room), np.inf))
        return np.maximum(accel, -self.max_brake_mps2)


def weak_follower(headway_s: float = 2.0) -> ReferenceFollower:
    """A deliberately weak follower, for demonstrations and tests of the adversary: the reference law with
    soft gains, no emergency brake and at most 3 m/s^2 of braking. A lead braking hard makes it collide."""
    return ReferenceFollower(headway_s=headway_s, gap_gain_per_s2=0.05, speed_gain_per_s=0.3,
                             emergency_brake=False, max_brake_mps2=3.0, name="weak")


@dataclasses.dataclass
class ScriptedLead:
    """Naturalistic lead driving with emergency manoeuvres, random per world and reproducible by seed.

    The lead holds a piecewise-constant acceleration: each segment picks cruising (a = 0, 3-10 s), a
    speed change towards a target speed drawn uniformly from the speed range (|a| in [0.3, 1.5] m/s^2,
    for as long as that takes) or, with probability `emergency_probability`, an emergency brake
    (a in [-6, -4] m/s^2, 1-3 s). The task's speed range also clips it (mjarl.core.limit_lead_accel).
    """

    emergency_probability: float = 0.1
    """Chance that a new segment is an emergency brake."""
    cruise_probability: float = 0.35
    """Chance that a new segment is cruising at constant speed."""
    speed_range_mps: tuple[float, float] = (17.0, 30.0)
    """Range the speed-change targets are drawn from, m/s (the task's lead speed range)."""
    control_timestep_s: float = 0.04
    name: str = "scripted"
    _accel: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0), repr=False)
    _steps_left: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, int), repr=False)
    _rngs: list = dataclasses.field(default_factory=list, repr=False)

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """New episodes in worlds `rows`; world rows[i] draws its segments from rngs[i]."""
        n = int(np.max(rows)) + 1 if len(rows) else 0
        if n > len(self._accel):
            grow = n - len(self._accel)
            self._accel = np.concatenate([self._accel, np.zeros(grow)])
            self._steps_left = np.concatenate([self._steps_left, np.zeros(grow, int)])
            self._rngs.extend([None] * grow)
        for row, rng in zip(rows, rngs, strict=True):
            self._rngs[row] = rng
            self._accel[row] = 0.0
            self._steps_left[row] = 0

    def _new_segment(self, row: int, speed_mps: float) -> None:
        rng = self._rngs[row]
        u = rng.random()
        if u < self.emergency_probability:
            accel, seconds = rng.uniform(-6.0, -4.0), rng.uniform(1.0, 3.0)
        elif u < self.emergency_probability + self.cruise_probability:
            accel, seconds = 0.0, rng.uniform(3.0, 10.0)
        else:
            target, magnitude = rng.uniform(*self.speed_range_mps), rng.uniform(0.3, 1.5)
            accel = float(np.copysign(magnitude, target - speed_mps))
            seconds = abs(target - speed_mps) / magnitude
        self._accel[row] = accel
        self._steps_left[row] = max(1, int(round(seconds / self.control_timestep_s)))

    def act(self, obs: Observation) -> np.ndarray:
        """Desired lead acceleration for every world, m/s^2."""
        for row in np.flatnonzero(self._steps_left[: len(obs.gap_m)] <= 0):
            self._new_segment(row, float(obs.lead_speed_mps[row]))
        self._steps_left -= 1
        return self._accel[: len(obs.gap_m)].copy()


FOLLOWERS = {"reference": ReferenceFollower, "weak": weak_follower}
LEADS = {"scripted": ScriptedLead}


def make_lead(name: str, **kwargs):
    """A fresh built-in lead driver by registry name (followers: `mjarl.followers.load`)."""
    if name not in LEADS:
        raise ValueError(f"unknown lead {name!r}; available: {sorted(LEADS)}")
    return LEADS[name](**kwargs)
