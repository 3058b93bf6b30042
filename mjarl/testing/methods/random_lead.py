"""`random`: the baseline any method worth its budget must beat."""

from __future__ import annotations

import dataclasses

import numpy as np

from mjarl.episodes.arena import Arena
from mjarl.testing.methods.base import AdversaryError, SteppedAdversary, unpack_array
from mjarl.testing.methods.registry import register


@dataclasses.dataclass(frozen=True)
class RandomConfig:
    """The `random` baseline's settings."""

    min_hold_s: float = 0.4
    """Shortest time an acceleration is held, s."""
    max_hold_s: float = 4.0
    """Longest time an acceleration is held, s."""

    def __post_init__(self) -> None:
        if not (0 < self.min_hold_s <= self.max_hold_s):
            raise AdversaryError(f"random needs 0 < min_hold_s <= max_hold_s, got {self.min_hold_s}, {self.max_hold_s}")


@register("random", "uniform random lead accelerations within the limits, each held 0.4-4 s (baseline)",
          settings=RandomConfig)
class RandomAdversary(SteppedAdversary):
    """Uniform random accelerations within the task's limits, each held for a duration drawn uniformly
    from [`min_hold_s`, `max_hold_s`]."""

    name = "random"

    def __init__(self, arena: Arena, seed: int, config: RandomConfig = RandomConfig()) -> None:
        self.config = config
        n = arena.num_worlds
        self.accel = np.zeros(n)
        self.hold_s = np.zeros(n)
        super().__init__(arena, seed)

    def episodes_started(self, rows: np.ndarray) -> None:
        self.hold_s[rows] = 0.0

    def act(self, view: np.ndarray) -> np.ndarray:
        due = np.flatnonzero(self.hold_s <= 0.0)
        if len(due):
            self.accel[due] = self.rng.uniform(*self.limits.accel_mps2, size=len(due))
            self.hold_s[due] = self.rng.uniform(self.config.min_hold_s, self.config.max_hold_s, size=len(due))
        self.hold_s -= self.limits.control_timestep_s
        return self.accel.copy()

    def _extra_state(self) -> dict:
        return {"accel": self.accel, "hold_s": self.hold_s}

    def _load_extra_state(self, state: dict) -> None:
        self.accel, self.hold_s = unpack_array(state["accel"]), unpack_array(state["hold_s"])
