"""A long reaction time (`reaction_delay`): a competent headway law acting 1.6 s late. See docs/zoo.md."""

from __future__ import annotations

import dataclasses

import numpy as np

from mjarl.agents.controllers import ReferenceFollower
from mjarl.agents.zoo.common import check_rows, positive
from mjarl.agents.zoo.registry import register
from mjarl.errors import ConfigError
from mjarl.sim.core import Observation
from mjarl.sim.rows import grow_rows


@register("reaction_delay", "a competent headway law acting on what it saw 1.6 s ago (human reaction time)")
@dataclasses.dataclass
class ReactionDelayFollower:
    """A competent headway controller (`ReferenceFollower`: the reference gains and its kinematic
    emergency brake) that acts on the world as it was `delay_s` ago: a pure dead time of 1.6 s.

    The law is stateless, so delaying what it sees and delaying what it does are the same thing; the
    follower computes the law on the current observation and applies the command computed `delay_s`
    earlier (a FIFO per world). A world that has just started has seen only its start: its buffer is
    filled with its first command.

    Weakness: everything it does is 1.6 s late. At 30 m/s that is 48 m driven before any reaction, and a
    lead that brakes hard has shed up to 9.6 m/s before the follower starts braking; the delayed loop is
    also poorly damped, so a lead that oscillates at its resonance makes the gap swing.

    Why realistic: brake reaction times of human drivers to unexpected events are about 1.5 s and
    spread beyond 2 s (M. Green, "How long does it take to stop? Methodological analysis of driver
    perception-brake times", Transportation Human Factors 2(3), 2000); road design assumes 2.5 s (AASHTO
    "A Policy on Geometric Design of Highways and Streets"). 1.6 s is a plain, not an extreme, value; it
    also stands for perception and actuation latency of an automated system with a slow sensing stack.
    """

    delay_s: float = 1.6
    """Pure delay between an observation and the command based on it, s (a multiple of the control step)."""
    control_timestep_s: float = 0.04
    """The task's control step, s."""
    name: str = "reaction_delay"

    def __post_init__(self) -> None:
        positive(self, "delay_s", "control_timestep_s")
        steps = self.delay_s / self.control_timestep_s
        if abs(steps - round(steps)) > 1e-9:
            raise ConfigError(
                f"ReactionDelayFollower.delay_s must be a multiple of the control step "
                f"{self.control_timestep_s} s, got {self.delay_s}"
            )
        self.delay_steps = int(round(steps))
        self._law = ReferenceFollower()
        self._queue = np.zeros((0, self.delay_steps))  # per world: oldest command first
        self._fresh = np.zeros(0, dtype=bool)

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """New episodes in `rows`: their buffers are refilled with their first command."""
        rows = np.asarray(rows, dtype=np.int64)
        self._queue = grow_rows(self._queue, rows, 0.0)
        self._fresh = grow_rows(self._fresh, rows, True)
        self._queue[rows] = 0.0
        self._fresh[rows] = True

    def act(self, obs: Observation) -> np.ndarray:
        """The command computed `delay_s` ago, for every world, m/s^2."""
        n = len(obs.gap_m)
        check_rows(len(self._queue), n, self.name)
        now = self._law.act(obs)
        queue = self._queue[:n]
        fresh = self._fresh[:n]
        queue[fresh] = now[fresh, None]
        self._fresh[:n] = False
        out = queue[:, 0].copy()
        queue[:, :-1] = queue[:, 1:]
        queue[:, -1] = now
        return out

    def state_dict(self) -> dict:
        """The pending commands of every world and which worlds have just started."""
        return {"queue_mps2": self._queue.copy(), "fresh": self._fresh.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()`."""
        queue = np.array(state["queue_mps2"], dtype=np.float64)
        if queue.ndim != 2 or queue.shape[1] != self.delay_steps:
            raise ConfigError(
                f"reaction_delay state holds {queue.shape} commands; this follower delays by {self.delay_steps} steps"
            )
        self._queue, self._fresh = queue, np.array(state["fresh"], dtype=bool)
