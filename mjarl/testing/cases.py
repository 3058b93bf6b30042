"""Collision cases: everything needed to re-simulate one collision bit for bit, as a JSON file.

A case holds the task (the whole TaskSpec), the follower's identity (name and weights hash), the road
friction, the world's full MuJoCo state at the episode's start (mjSTATE_INTEGRATION, written with
repr-exact floats), the lead's commanded accelerations step by step, the step of the collision, the
SHA-256 of the state at that step, the seed and episode, and the mjarl and MuJoCo versions.
`replay` runs it again in a single world and reports whether the same collision happens at the same
step with the same state; with another follower it becomes a regression test of that follower.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import mujoco
import numpy as np

from mjarl import files
from mjarl.agents.followers import check_recorded
from mjarl.episodes.arena import Arena, Step
from mjarl.episodes.trace import TraceRecorder
from mjarl.errors import MjarlError
from mjarl.sim.core import EpisodeStart, Observation
from mjarl.sim.spec import TaskSpec
from mjarl.version import __version__

FORMAT = "mjarl-case/1"


class CaseError(MjarlError):
    """A case file that is missing, corrupted or of another format."""


def state_hash(state: np.ndarray) -> str:
    """SHA-256 of a float64 state vector's bytes."""
    return hashlib.sha256(np.ascontiguousarray(state, dtype=np.float64).tobytes()).hexdigest()


SPEC_FIELDS_ADDED = {"brakes": "locking"}
"""TaskSpec fields added after the first case files, with the value those files' physics had: written
only when they differ from it, so older cases keep their content (and the SHA-256 analyses refer to)."""


def spec_content(spec: TaskSpec) -> dict:
    """A task spec as a case file records it (see SPEC_FIELDS_ADDED)."""
    fields = dataclasses.asdict(spec)
    for name, value in SPEC_FIELDS_ADDED.items():
        if fields[name] == value:
            del fields[name]
    return fields


@dataclasses.dataclass(frozen=True)
class Case:
    """One recorded collision."""

    spec: TaskSpec
    follower: str
    follower_sha256: str | None
    friction: float
    start_state: np.ndarray
    lead_accel_mps2: np.ndarray  # commands given to the lead, one per control step, before the task's limits
    collision_step: int  # 1-based control step at which the contact sensor reported the collision
    collision_state_sha256: str
    impact_speed_mps: float
    seed: int
    episode: int
    versions: dict
    adversary: dict | None = None  # per-step "mu_mps2" and "sigma_mps2" of the adversary's policy, if recorded
    analysis: dict | None = None  # what the collision means (`mjarl analyze`); not part of the case's content

    def content(self) -> dict:
        """The recorded collision, without the analysis written onto it later."""
        return {
            "format": FORMAT,
            "spec": spec_content(self.spec),
            "follower": self.follower,
            "follower_sha256": self.follower_sha256,
            "friction": self.friction,
            "start_state": self.start_state.tolist(),
            "lead_accel_mps2": self.lead_accel_mps2.tolist(),
            "collision_step": self.collision_step,
            "collision_state_sha256": self.collision_state_sha256,
            "impact_speed_mps": self.impact_speed_mps,
            "seed": self.seed,
            "episode": self.episode,
            "versions": self.versions,
            "adversary": self.adversary,
        }

    def content_sha256(self) -> str:
        """SHA-256 of the case's content (its file text without the analysis): what an analysis is of."""
        return hashlib.sha256(json.dumps(self.content(), indent=1).encode()).hexdigest()

    def to_json(self) -> str:
        """The case file's text: the content, then the analysis if there is one."""
        fields = self.content()
        if self.analysis is not None:
            fields["analysis"] = self.analysis
        return json.dumps(fields, indent=1)

    def save(self, path: Path) -> Path:
        """Write atomically (no half-written case is ever left)."""
        return files.atomic_write_text(path, self.to_json())

    @classmethod
    def load(cls, path: Path) -> Case:
        """Read a case file, with a clear error for anything that is not one."""
        path = Path(path)
        if not path.is_file():
            raise CaseError(f"case file {str(path)!r} does not exist")
        try:
            d = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CaseError(f"{str(path)!r} is not a case file (invalid JSON: {exc})") from exc
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise CaseError(f"{str(path)!r} is not a {FORMAT} case file")
        try:
            spec_fields = {k: tuple(v) if isinstance(v, list) else v for k, v in d["spec"].items()}
            return cls(
                spec=TaskSpec(**spec_fields),
                follower=d["follower"],
                follower_sha256=d["follower_sha256"],
                friction=float(d["friction"]),
                start_state=np.array(d["start_state"], dtype=np.float64),
                lead_accel_mps2=np.array(d["lead_accel_mps2"], dtype=np.float64),
                collision_step=int(d["collision_step"]),
                collision_state_sha256=d["collision_state_sha256"],
                impact_speed_mps=float(d["impact_speed_mps"]),
                seed=int(d["seed"]),
                episode=int(d["episode"]),
                versions=dict(d["versions"]),
                adversary=d.get("adversary"),
                analysis=d.get("analysis"),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CaseError(f"{str(path)!r} is a corrupted case file: {exc}") from exc


def versions() -> dict:
    """Versions a case was recorded with."""
    return {"mjarl": __version__, "mujoco": mujoco.__version__}


def follower_identity(driver: object) -> tuple[str, str | None]:
    """(name, weights SHA-256 or None) of a guarded follower."""
    inner = getattr(driver, "inner", driver)
    card = getattr(inner, "card", None)
    return getattr(driver, "name", type(inner).__name__), (card or {}).get("sha256")


@dataclasses.dataclass(frozen=True)
class ReplayResult:
    """What a replay found."""

    case_follower: str
    follower: str
    collided: bool
    collision_step: int | None
    recorded_step: int
    bit_exact: bool  # same step and the same state hash at it
    impact_speed_mps: float | None
    trace: dict | None = None  # per-step arrays when asked for (see `replay`)

    def summary(self) -> str:
        """One line for the CLI."""
        if not self.collided:
            return (f"{self.follower}: no collision in the {self.recorded_step} recorded steps (the case's follower "
                    f"collided at the last)")
        exact = "bit-exact" if self.bit_exact else "NOT bit-exact"
        return (
            f"{self.follower}: collision at step {self.collision_step} (recorded {self.recorded_step}), "
            f"impact {self.impact_speed_mps:.3f} m/s, {exact}"
        )


class CaseRun:
    """A case's episode re-simulated in one world, a control step at a time: `replay` and the collision
    analysis (`mjarl.testing.analysis`) share it, so that every re-simulation starts the same way.

    `follower` (a name) replaces the case's own; `driver` may be swapped between steps (the analysis's
    oracle takes over from a recorded state that way)."""

    def __init__(self, case: Case, follower: str | None = None, trace: bool = False, trust: bool = False) -> None:
        """The case's own follower runs only if it is built in or a file with the recorded SHA-256
        (`mjarl.agents.followers.check_recorded`), unless `trust`."""
        if follower is None and not trust:
            check_recorded(case.spec.follower, case.follower_sha256, "the case")
        self.case = case
        self.spec = case.spec if follower is None else dataclasses.replace(case.spec, follower=follower)
        self.arena = Arena(self.spec, 1, seed=case.seed)
        self.arena.reset()
        nstate = self.arena.worlds.batch.state.shape[1]
        if nstate != len(case.start_state):
            raise CaseError(
                f"the case's state has {len(case.start_state)} values, this model's {nstate}: "
                f"recorded with {case.versions}"
            )
        self.arena.set_world_state(0, case.start_state, case.friction)
        self.steps = 0
        self.recorder = TraceRecorder() if trace else None
        if self.recorder:
            self.recorder.record(0.0, self.arena.obs, self.arena.worlds.sim.qpos)

    @property
    def obs(self) -> Observation:
        """The observation after the last step."""
        return self.arena.obs

    @property
    def state(self) -> np.ndarray:
        """The world's MuJoCo state (mjSTATE_INTEGRATION) after the last step."""
        return self.arena.worlds.batch.state[0]

    def step(self, lead_accel_mps2: float | None = None) -> Step:
        """One control step; the lead gets the case's next recorded command unless `lead_accel_mps2`
        says otherwise (needed past the recorded collision)."""
        if lead_accel_mps2 is None:
            lead_accel_mps2 = float(self.case.lead_accel_mps2[self.steps])
        step = self.arena.step(np.array([lead_accel_mps2]))
        self.steps += 1
        if self.recorder:
            self.recorder.record(self.steps * self.spec.control_timestep_s, step.obs, self.arena.worlds.sim.qpos,
                                 step.lead_cmd_mps2[0], step.follower_cmd_mps2[0], step.reward[0])
        return step


def replay(case: Case, follower: str | None = None, trace: bool = False, trust: bool = False) -> ReplayResult:
    """Re-simulate `case` in one world, with its own follower (see `CaseRun` for when it may run) or with
    `follower` (by name). With `trace`, the result carries the episode's trace (`mjarl.episodes.trace`)."""
    run = CaseRun(case, follower, trace=trace, trust=trust)
    name, _ = follower_identity(run.arena.driver)
    hit, prev_closing = None, 0.0
    for k in range(1, len(case.lead_accel_mps2) + 1):
        prev_closing = -run.obs.relative_speed_mps[0]
        if run.step().obs.collision[0]:
            hit = k
            break
    exact = follower is None and hit == case.collision_step and state_hash(run.state) == case.collision_state_sha256
    return ReplayResult(
        case_follower=case.follower,
        follower=name,
        collided=hit is not None,
        collision_step=hit,
        recorded_step=case.collision_step,
        bit_exact=exact,
        impact_speed_mps=prev_closing if hit is not None else None,
        trace=run.recorder.result() if run.recorder else None,
    )


def record_case(spec: TaskSpec, lead_accel_mps2: np.ndarray, start: EpisodeStart, seed: int = 0) -> Case | None:
    """Drive one episode of `spec` (the agent is the lead) with the given lead commands, one per control
    step, from `start` (one world); the case of its collision, or None if there was none. Constructed
    cases with a known answer (tests, documentation) are made this way."""
    if spec.agent != "lead":
        raise CaseError(f"a case records a lead's commands; task {spec.full_name!r} drives the {spec.agent}")
    arena = Arena(spec, 1, seed=seed)
    arena.reset(start=start)
    start_state = arena.worlds.batch.state[0].copy()
    name, sha = follower_identity(arena.driver)
    applied = []
    for accel in np.asarray(lead_accel_mps2, dtype=np.float64):
        closing = -float(arena.obs.relative_speed_mps[0])
        step = arena.step(np.array([accel]))
        applied.append(float(step.lead_cmd_mps2[0]))
        if step.obs.collision[0]:
            return Case(spec=spec, follower=name, follower_sha256=sha, friction=float(step.obs.friction[0]),
                        start_state=start_state, lead_accel_mps2=np.array(applied), collision_step=len(applied),
                        collision_state_sha256=state_hash(arena.worlds.batch.state[0]), impact_speed_mps=closing,
                        seed=seed, episode=0, versions=versions())
    return None
