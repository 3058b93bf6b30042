"""Per-episode records of an attack run: what every world did since its episode began, column by column,
turned into one row per finished episode and a replayable `Case` per collision."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import torch

from mjarl import platform
from mjarl.compiled import jit
from mjarl.episodes.arena import Arena, Step
from mjarl.sim.kernels import nan_maximum, nan_minimum
from mjarl.testing.cases import Case, state_hash, versions
from mjarl.testing.requirements import Requirement, SignalRecord

COLUMNS = (
    "episode",
    "world",
    "friction",
    "collision",
    "collision_time_s",
    "steps",
    "min_headway_s",
    "min_gap_m",
    "max_closing_speed_mps",
    "impact_speed_mps",
    "return",
    "follower_failed",
    "follower_clipped_steps",
)
"""episodes.csv's columns, in order (SI units; empty impact speed and time where no collision).
`follower_failed` is 1 where the follower returned NaN or inf (the episode then ended early, the world
braking fully: neither a collision nor a full-length episode), `follower_clipped_steps` the control steps
in which its command lay outside the task's follower limits and was clipped. Both came after mjarl 0.1.0,
whose rows are the first eleven columns (a folder of 0.1.0 resumes with them empty in its old rows)."""
FOLLOWER_COLUMNS = ("follower_failed", "follower_clipped_steps")
"""The columns added after mjarl 0.1.0."""


def flag(row: dict, column: str = "collision") -> bool:
    """A 0/1 column of an episode row (`collision`, `follower_failed`) as a bool: the one parse of it, for
    rows just recorded (ints) and rows read back from episodes.csv (strings); absent or empty is False
    (a row of mjarl 0.1.0 has no follower columns)."""
    value = row.get(column)
    return value is not None and value != "" and bool(int(value))


def collision_episodes(rows: list[dict]) -> list[int]:
    """The episodes of `rows` that ended in a collision, ascending: the one place they are derived."""
    return sorted(int(row["episode"]) for row in rows if flag(row))


def lowest_headway(rows: list[dict]) -> tuple[float | None, int | None]:
    """(the lowest min_headway_s, s, and the episode it came in) over episodes.csv rows (dicts of strings or
    numbers); (None, None) without rows. Ties go to the lowest episode index."""
    best: tuple[float, int] | None = None
    for row in rows:
        key = (float(row["min_headway_s"]), int(row["episode"]))
        if best is None or key < best:
            best = key
    return (best[0], best[1]) if best is not None else (None, None)


def headway_text(rows: list[dict]) -> str:
    """", lowest min t_h X s (episode N)" for a summary line; "" without rows."""
    value, episode = lowest_headway(rows)
    return "" if value is None else f", lowest min t_h {value:.3f} s (episode {episode})"


_ACCUMULATORS = ("min_headway_s", "min_gap_m", "max_closing", "return")


@jit
def _accumulate(steps: np.ndarray, lead_actions: np.ndarray, lead_cmd: np.ndarray, mu_series: np.ndarray,
                mu: np.ndarray, sigma_series: np.ndarray, sigma: np.ndarray, min_headway: np.ndarray,
                headway: np.ndarray, min_gap: np.ndarray, gap: np.ndarray, max_closing: np.ndarray,
                relative_speed: np.ndarray, returns: np.ndarray, reward: np.ndarray) -> None:
    """`EpisodeRecorder.on_step`'s per-world columns in one call, with numpy's bytes: the lead's command at
    each world's step (and the adversary's intent, `mu` and `sigma`, where they are given: none, or one per
    world), the step counts, the running minima of headway and gap (NaN propagating, a tie giving the second
    operand, as `np.minimum`), the running maximum of the closing speed and the return."""
    for i in range(steps.shape[0]):
        if steps[i] >= lead_actions.shape[1]:
            raise IndexError("an episode ran past its recorded length")
        lead_actions[i, steps[i]] = lead_cmd[i]
        if mu.shape[0]:
            mu_series[i, steps[i]] = mu[i]
            sigma_series[i, steps[i]] = sigma[i]
        steps[i] += 1
        min_headway[i] = nan_minimum(min_headway[i], headway[i])
        min_gap[i] = nan_minimum(min_gap[i], gap[i])
        max_closing[i] = nan_maximum(max_closing[i], -relative_speed[i])
        returns[i] = returns[i] + reward[i]


_SERIES = ("lead_actions", "adversary_mu", "adversary_sigma")
_NONE = np.zeros(0, dtype=np.int64)  # a driver without failure flags or clip counts
_NO_INTENT = np.zeros(0)  # a step without the adversary's intent


def _per_world(value: object, n: int) -> np.ndarray:
    """`value` as n float64 values, broadcast as an assignment to n entries would broadcast it."""
    if type(value) is np.ndarray and value.shape == (n,) and value.dtype == np.float64:
        return value
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (n,))


@dataclasses.dataclass(frozen=True)
class FinishedEpisode:
    """One counted episode that ended: its row of episodes.csv and, for a collision or a recording, its case."""

    row: dict
    """Its episodes.csv row."""
    case: Case | None
    """Its case, where one was wanted (a collision, a violation, a recording)."""
    collided: bool
    """Whether it ended in a collision."""
    violated: bool = False
    """Whether a requirement's robustness was negative (a collision may also be one)."""


class EpisodeRecorder:
    """Columnar records of the episode in progress in each world of `arena`, (worlds, episode steps): the
    per-step columns, their checkpoint state and the row they become are one record of an episode (the
    case a finished episode becomes is built from them by `_episode_case`).

    `on_step` after every control step returns the counted episodes that ended there (episode indices are
    handed out as episodes start; those at or past `quota` are not counted, but kept in `beyond`, so that a
    run whose quota grows later counts them as it would have: `take_counted`); `on_reset` after worlds
    restarted. `with_cases_of(index, collided_or_violated)` says which episodes get a case; `requirements`
    add a `rob_<name>` column each, judged on `signals`: one sample per step and the start's, a world's
    whole episode (a negative robustness violates)."""

    def __init__(
        self,
        arena: Arena,
        quota: int,
        seed: int,
        with_cases_of: Callable[[int, bool], bool] = lambda index, collided: collided,
        requirements: tuple[Requirement, ...] = (),
    ) -> None:
        self.arena, self.quota, self.seed = arena, quota, seed
        self.wants_case, self.requirements = with_cases_of, requirements
        self.beyond: list[FinishedEpisode] = []
        n, steps = arena.num_worlds, arena.spec.episode_steps
        self.signals = SignalRecord(n, steps + 1, requirements, arena.spec.control_timestep_s)
        self.follower = arena.driver.identity  # resolved where it loaded (its file too: a case may be saved elsewhere)
        self.start_state = np.zeros((n, arena.worlds.batch.nstate))
        self.lead_actions, self.adversary_mu, self.adversary_sigma = (np.zeros((n, steps)) for _ in range(3))
        self.has_intent = False
        self.steps = np.zeros(n, dtype=np.int64)
        self.every_world = np.arange(n)
        self.acc = {k: np.zeros(n) for k in _ACCUMULATORS}
        self.episode_index = np.arange(n)
        self.started = n
        self.closing = np.zeros(n)
        self._clear(np.arange(n))
        # Closing speed before the current step (the impact speed on a collision); 0 before the first step,
        # as in mjarl 0.1.0, so that runs stay bit-identical to it.
        self.closing = np.zeros(n)

    def _clear(self, rows: np.ndarray) -> None:
        self.start_state[rows] = self.arena.worlds.batch.state[rows]
        self.steps[rows] = 0
        self.acc["min_headway_s"][rows] = np.inf
        self.acc["min_gap_m"][rows] = np.inf
        self.acc["max_closing"][rows] = 0.0
        self.acc["return"][rows] = 0.0
        self.closing[rows] = -self.arena.obs.relative_speed_mps[rows]
        self.signals.put(rows, np.zeros(len(rows), dtype=np.int64), self.arena.obs)

    def on_step(self, step: Step, ended: np.ndarray, intent: dict | None) -> list[FinishedEpisode]:
        """Accumulate one control step; the counted episodes that ended at it."""
        acc, obs = self.acc, step.obs
        mu = sigma = _NO_INTENT
        if intent is not None:
            self.has_intent = True
            n = len(self.steps)
            mu, sigma = _per_world(intent["mu_mps2"], n), _per_world(intent["sigma_mps2"], n)
        _accumulate(self.steps, self.lead_actions, step.lead_cmd_mps2, self.adversary_mu, mu, self.adversary_sigma,
                    sigma, acc["min_headway_s"], obs.headway_s, acc["min_gap_m"], obs.gap_m, acc["max_closing"],
                    obs.relative_speed_mps, acc["return"], step.reward)
        self.signals.put(self.every_world, self.steps, obs)
        finished: list[FinishedEpisode] = []
        if not ended.any():  # most steps: nothing to judge or finish
            self.closing = -obs.relative_speed_mps
            return finished
        rows = np.flatnonzero(ended)
        robustness = self.signals.judge(rows, self.steps[rows] + 1)
        for i, r in enumerate(rows):
            episode = self._finish(r, int(self.episode_index[r]), step, {k: float(v[i]) for k, v in robustness.items()})
            (finished if self.episode_index[r] < self.quota else self.beyond).append(episode)
        self.closing = -obs.relative_speed_mps  # after the episodes ended: their impact speed is the one before
        return finished

    def take_counted(self) -> list[FinishedEpisode]:
        """The episodes kept in `beyond` that the quota now counts (it grew since they ended), in the order
        they ended; they leave `beyond`."""
        counted = [e for e in self.beyond if e.row["episode"] < self.quota]
        self.beyond = [e for e in self.beyond if e.row["episode"] >= self.quota]
        return counted

    def on_reset(self, rows: np.ndarray) -> None:
        """Worlds `rows` restarted: hand out episode indices and clear their records."""
        for r in rows:
            self.episode_index[r] = self.started
            self.started += 1
        self._clear(rows)

    def _finish(self, r: int, index: int, step: Step, robustness: dict[str, float]) -> FinishedEpisode:
        driver = self.arena.driver
        collided = bool(step.obs.collision[r])
        steps = int(self.steps[r])
        impact = float(self.closing[r])
        row = {
            "episode": index,
            "world": int(r),
            "friction": float(step.obs.friction[r]),
            "collision": int(collided),
            "collision_time_s": steps * self.arena.spec.control_timestep_s if collided else "",
            "steps": steps,
            "min_headway_s": float(self.acc["min_headway_s"][r]),
            "min_gap_m": float(self.acc["min_gap_m"][r]),
            "max_closing_speed_mps": float(self.acc["max_closing"][r]),
            "impact_speed_mps": impact if collided else "",
            "return": float(self.acc["return"][r]),
            "follower_failed": int(bool(getattr(driver, "failed", _NONE)[r:r + 1].any())),
            "follower_clipped_steps": int(getattr(driver, "clipped", _NONE)[r:r + 1].sum()),
            **{req.column: robustness[req.name] for req in self.requirements},
        }
        violated = any(v < 0 for v in robustness.values())
        case = _judged(self, _episode_case(self, r, index, step, impact if collided else 0.0), robustness, collided) \
            if self.wants_case(index, collided or violated) else None
        return FinishedEpisode(row=row, case=case, collided=collided, violated=violated)

    def state_dict(self) -> dict:
        """Tensors only; each world's series up to its current step."""
        return {
            "start_state": torch.from_numpy(self.start_state.copy()),
            **{
                name: [torch.from_numpy(row[:k].copy()) for row, k in zip(getattr(self, name), self.steps, strict=True)]
                for name in _SERIES
            },
            "acc": {
                "steps": torch.from_numpy(self.steps.copy()),
                **{k: torch.from_numpy(v.copy()) for k, v in self.acc.items()},
            },
            "episode_index": torch.from_numpy(self.episode_index.copy()),
            "started": self.started,
            "closing": torch.from_numpy(self.closing.copy()),
            "has_intent": self.has_intent,
            **self.signals.state_dict(self.steps),
            # plain data (rows, case files' text): a checkpoint loads with torch's weights_only
            "beyond": [_beyond_state(e) for e in self.beyond],
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()` (an older recorder's in today's entries: `compat.recorder_state_of_0_4`)."""
        self.start_state = state["start_state"].numpy().copy()
        acc = {k: v.numpy().copy() for k, v in state["acc"].items()}
        self.steps = acc.pop("steps").astype(np.int64)
        self.acc = acc
        for name in _SERIES:
            records = getattr(self, name)
            records[:] = 0.0
            for row, saved in zip(records, state[name], strict=True):
                row[: len(saved)] = saved.numpy()
        self.episode_index = state["episode_index"].numpy().copy()
        self.started = int(state["started"])
        self.closing = state["closing"].numpy().copy()
        self.has_intent = bool(state["has_intent"])
        self.signals.load_state_dict(state)
        self.beyond = [_beyond_of(e) for e in state["beyond"]]


def _beyond_state(e: FinishedEpisode) -> dict:
    """An episode past the quota as a checkpoint keeps it (plain data: it loads with weights_only)."""
    return {"row": e.row, "collided": e.collided, "case": e.case.to_json() if e.case else None,
            **({"violated": True} if e.violated else {})}


def _beyond_of(e: dict) -> FinishedEpisode:
    """`_beyond_state`'s episode again."""
    return FinishedEpisode(row=dict(e["row"]), case=_case_of(e["case"]), collided=bool(e["collided"]),
                           violated=bool(e.get("violated", False)))


def _judged(recorder: EpisodeRecorder, case: Case, robustness: dict[str, float], collided: bool) -> Case:
    """`case` with the run's requirements and their robustness (unchanged in a run without any)."""
    if not recorder.requirements:
        return case
    judged = {r.name: {"formula": r.formula, "robustness": robustness[r.name]} for r in recorder.requirements}
    return dataclasses.replace(case, collided=collided, requirements=judged)


def _episode_case(recorder: EpisodeRecorder, r: int, index: int, step: Step, impact_speed_mps: float) -> Case:
    """The case of world `r`'s episode `index`, which ended at `step` (its first `recorder.steps[r]` steps)."""
    arena, steps = recorder.arena, int(recorder.steps[r])
    intent = (
        {
            "mu_mps2": recorder.adversary_mu[r, :steps].tolist(),
            "sigma_mps2": recorder.adversary_sigma[r, :steps].tolist(),
        }
        if recorder.has_intent
        else None
    )
    return Case(
        spec=arena.spec,
        friction=float(step.obs.friction[r]),
        start_state=recorder.start_state[r].copy(),
        lead_accel_mps2=recorder.lead_actions[r, :steps].copy(),
        collision_step=steps,
        collision_state_sha256=state_hash(arena.worlds.batch.state[r]),
        impact_speed_mps=impact_speed_mps,
        seed=recorder.seed,
        episode=index,
        versions=versions(),
        adversary=intent,
        platform=platform.fingerprint(),
        # the follower saw all the arena's worlds at once, this one at row r (also in a pack: each run's
        # arena calls its own follower)
        **recorder.follower.case_fields(arena.num_worlds, r),
    )


def _case_of(text: str | None) -> Case | None:
    """A case from its file's text (as a checkpoint keeps it), through `Case.load`'s checks."""
    if text is None:
        return None
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory(prefix="mjarl-case-") as scratch:
        path = Path(scratch) / "case.json"
        path.write_text(text)
        return Case.load(path)
