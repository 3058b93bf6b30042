"""How dangerous a lead's doing was: the monitors the searches score by (as VerifAI's monitors or the
AST Toolbox's reward), apart from any method that learns from them.

- `episode_score`: an episode (or a profile) by its least headway, a collision below any headway and
  the harder the lower (`cem`, `mjarl search`).
- `CycleDanger`: each manoeuvre cycle by the most dangerous moment it caused, from its brake onset to
  the lead's next deceleration for another reason (`scripted`, `strong`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mjarl.agents import strategies
from mjarl.agents.strategies import BRAKE
from mjarl.episodes.arena import Step

COLLISION_SCORE = -1e3
"""A collision's score, less its closing speed: below any score of a cycle without one."""
SCORING_WINDOW = "brake-to-next-deceleration"
"""Checkpoint tag of `CycleDanger`'s window (checkpoints of the earlier window, mjarl 0.3, lack it)."""
WINDOW_STATE = (
    "cycle_tag",
    "window_open",
    "window_is_current",
    "window_theta",
    "window_tag",
    "window_min_danger_s",
    "window_max_closing_mps",
)
"""The arrays of a `CycleDanger` a checkpoint holds, under these names."""

Scored = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]
"""`scored(rows, theta, tag, score)`: cycles drawn from `tag` with parameters `theta` in worlds `rows`
scored `score` (lower is more dangerous)."""


def episode_score(collided: np.ndarray, closing_mps: np.ndarray, min_headway_s: np.ndarray) -> np.ndarray:
    """Lower is more dangerous: the least headway of an episode, or -(closing speed at impact)."""
    return np.where(collided, -closing_mps, min_headway_s)


class CycleDanger:
    """Scores each cycle of a `strategies.Manoeuvre` by the least headway left once the closing speed is
    cancelled at `DANGER_DECEL_MPS2` (a collision scores `COLLISION_SCORE` less its closing speed).

    A cycle's window opens at its brake onset and stays open, past the cycle's own end, until the lead
    next decelerates (by `WINDOW_CLOSING_DECEL_MPS2` or more) for another reason, or the episode ends: a
    follower that reacts late, or that undershoots and then closes in again, reaches its lowest headway
    seconds after the lead stopped braking, often while the next cycle already accelerates away. Until
    the lead decelerates again, nothing else the lead does can have caused that headway."""

    WINDOW_CLOSING_DECEL_MPS2 = 0.5
    DANGER_DECEL_MPS2 = 4.0

    def __init__(self, worlds: int, params: int) -> None:
        self.cycle_tag = np.zeros(worlds, dtype=np.int64)
        """What the method chose each world's current cycle from (passed back with its score)."""
        self.window_open = np.zeros(worlds, dtype=bool)
        self.window_is_current = np.zeros(worlds, dtype=bool)  # the open window belongs to the current cycle
        self.window_theta = np.zeros((worlds, params))
        self.window_tag = np.zeros(worlds, dtype=np.int64)
        self.window_min_danger_s = np.full(worlds, np.inf)
        self.window_max_closing_mps = np.zeros(worlds)

    def cycles_started(self, rows: np.ndarray) -> None:
        self.window_is_current[rows] = False

    def episodes_started(self, rows: np.ndarray) -> None:
        self.window_open[rows] = False

    def _close(self, rows: np.ndarray, score: np.ndarray, scored: Scored) -> None:
        if len(rows):
            self.window_open[rows] = False
            scored(rows, self.window_theta[rows].copy(), self.window_tag[rows].copy(), score)

    def observe(self, step: Step, ended: np.ndarray, view: np.ndarray, accel: np.ndarray,
                machine: strategies.Manoeuvre, scored: Scored) -> None:
        """One control step: open, update and close windows, calling `scored` for every cycle scored."""
        n = len(view)
        phase, done = machine.phase[:n], machine.cycle_done[:n]
        v_f, _, v_rel, headway = strategies.split_view(view)
        closing = -v_rel
        # The danger of a moment: the headway left once the closing speed is cancelled at
        # `DANGER_DECEL_MPS2` (a gap closed at 9 m/s is nearer a collision than the same gap held).
        remaining_m = headway * v_f - np.maximum(closing, 0.0) ** 2 / (2 * self.DANGER_DECEL_MPS2)
        danger = remaining_m / np.maximum(v_f, 1.0)
        # The lead decelerated for a reason other than the open window's own brake: that window closes.
        own_brake = self.window_is_current[:n] & (phase == BRAKE) & ~done
        decelerated = np.asarray(accel[:n]) <= -self.WINDOW_CLOSING_DECEL_MPS2
        braked = (phase >= BRAKE) | done
        onset = braked & ~self.window_is_current[:n]  # this cycle's brake began this step
        superseded = np.flatnonzero(self.window_open[:n] & ((decelerated & ~own_brake) | onset))
        self._close(superseded, self.window_min_danger_s[superseded], scored)
        rows = np.flatnonzero(onset)
        self.window_open[rows] = self.window_is_current[rows] = True
        self.window_theta[rows] = machine.theta[rows]
        self.window_tag[rows] = self.cycle_tag[rows]
        self.window_min_danger_s[rows], self.window_max_closing_mps[rows] = np.inf, 0.0
        open_ = self.window_open[:n]
        self.window_min_danger_s[:n] = np.where(
            open_, np.minimum(self.window_min_danger_s[:n], danger), self.window_min_danger_s[:n]
        )
        self.window_max_closing_mps[:n] = np.where(
            open_, np.maximum(self.window_max_closing_mps[:n], closing), self.window_max_closing_mps[:n]
        )
        collided = step.terminated
        # A collision before any brake of its episode is the current cycle's doing.
        early = np.flatnonzero(collided & ~open_)
        if len(early):
            scored(early, machine.theta[early].copy(), self.cycle_tag[early].copy(),
                   COLLISION_SCORE - np.maximum(closing[early], 0.0))
        rows = np.flatnonzero(open_ & (collided | ended))
        hit = COLLISION_SCORE - self.window_max_closing_mps[rows]
        self._close(rows, np.where(collided[rows], hit, self.window_min_danger_s[rows]), scored)
