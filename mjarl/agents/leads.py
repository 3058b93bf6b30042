"""Scripted lead drivers, for the car the agent does not drive when the agent is the follower.

A driver is batched: `reset(rows, rngs)` starts new episodes in the worlds `rows`, each with its own
generator, and `act(obs)` returns the desired acceleration in m/s^2 for every world, shape (N,). The
longitudinal controller and the task's limits apply to whatever a driver asks for.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjarl.agents import strategies
from mjarl.errors import MjarlError
from mjarl.sim.core import Observation
from mjarl.sim.rows import grow_rows


@dataclasses.dataclass
class ScriptedLead:
    """Naturalistic lead driving with emergency manoeuvres, random per world and reproducible by seed.

    The lead holds a piecewise-constant acceleration: each segment picks cruising (a = 0, 3-10 s), a
    speed change towards a target speed drawn uniformly from the speed range (|a| in [0.3, 1.5] m/s^2,
    for as long as that takes) or, with probability `emergency_probability`, an emergency brake
    (a in [-6, -4] m/s^2, 1-3 s). The task's speed range also clips it (mjarl.sim.core.limit_lead_accel).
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
        self._accel = grow_rows(self._accel, rows, 0.0)
        self._steps_left = grow_rows(self._steps_left, rows, 0)
        grow_rows(self._rngs, rows, None)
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
            self._new_segment(int(row), float(obs.lead_speed_mps[row]))
        self._steps_left -= 1
        return self._accel[: len(obs.gap_m)].copy()

    def state_dict(self) -> dict[str, np.ndarray]:
        """The current segment of every world (its generators are the caller's: they are not included)."""
        return {"accel_mps2": self._accel.copy(), "steps_left": self._steps_left.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()`."""
        self._accel = np.array(state["accel_mps2"], dtype=np.float64)
        self._steps_left = np.array(state["steps_left"], dtype=np.int64)


def _scripted(speed_range_mps, control_timestep_s, accel_range_mps2):
    return ScriptedLead(speed_range_mps=speed_range_mps, control_timestep_s=control_timestep_s)


def _strategy(name):
    def make(speed_range_mps, control_timestep_s, accel_range_mps2):
        return strategies.StrategyLead(name, speed_range_mps, control_timestep_s, accel_range_mps2)
    return make


LEADS = {"scripted": _scripted, "telegraph": strategies.TelegraphLead,
         **{name: _strategy(name) for name in strategies.STRATEGY_BOXES}}
"""Built-in leads by name (the task's `lead` field): the naturalistic `scripted` lead and the strategy
library (`mjarl.agents.strategies`)."""


def make_lead(name: str, speed_range_mps: tuple[float, float], control_timestep_s: float,
              accel_range_mps2: tuple[float, float]):
    """A fresh built-in lead driver by registry name, within the task's limits."""
    if name not in LEADS:
        raise MjarlError(f"unknown lead {name!r}; available: {sorted(LEADS)}")
    return LEADS[name](speed_range_mps=tuple(speed_range_mps), control_timestep_s=control_timestep_s,
                       accel_range_mps2=tuple(accel_range_mps2))
