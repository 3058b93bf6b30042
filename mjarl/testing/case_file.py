"""The case file: a recorded collision (`Case`) as JSON, and the checks every entry passes on reading it.

What a case holds and how it replays are in `mjarl.testing.cases`. A case file is data from elsewhere, so
`Case.load` checks every field (types, ranges, sizes) before it reaches the simulator.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from mjarl import files, reading
from mjarl.errors import MjarlError
from mjarl.sim.core import MAX_WORLDS
from mjarl.sim.spec import TaskSpec

FORMAT = "mjarl-case/1"
VIOLATION_FORMAT = "mjarl-case/2"
"""A case of an episode that broke a requirement without colliding (`Case.collided` False): a format of
its own, so that a reader of format 1 refuses it instead of replaying it as a collision that never comes."""
FORMATS = (FORMAT, VIOLATION_FORMAT)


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
    """One recorded collision, or (`collided` False) one episode that broke a requirement: then
    `collision_step` is the episode's last step and `collision_state_sha256` the state there."""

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
    geometry: dict | None = None  # {"worlds": N, "row": i}: the batch the follower was evaluated in; None: alone
    platform: dict | None = None  # `mjarl.platform.fingerprint()` where it was recorded; not part of the content
    follower_path: str | None = None  # absolute location of the follower file; not part of the content
    origin: dict | None = None  # the case a minimized one came from (`mjarl.testing.minimize`); not content
    follower_looked: tuple[str, ...] = dataclasses.field(default=(), compare=False)  # where `load` looked for it
    requirements: dict | None = None  # {name: {"formula", "robustness"}} of an attack with --spec; content
    collided: bool = True  # False: a requirement's violation without a collision (VIOLATION_FORMAT)

    def content(self) -> dict:
        """The recorded collision, without the analysis written onto it later."""
        return {
            "format": FORMAT if self.collided else VIOLATION_FORMAT,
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
            # written only where recorded, so that cases from before it keep their content (and hash)
            **({"geometry": self.geometry} if self.geometry is not None else {}),
            **({"requirements": self.requirements} if self.requirements is not None else {}),
            **({} if self.collided else {"collided": False}),
        }

    def content_sha256(self) -> str:
        """SHA-256 of the case's content (its file text without the analysis): what an analysis is of."""
        return hashlib.sha256(json.dumps(self.content(), indent=1).encode()).hexdigest()

    def to_json(self, path: str | Path | None = None) -> str:
        """The case file's text: the content, then the platform, the follower file's location (relative
        to the case file at `path`, and absolute) and the analysis where there are."""
        fields = self.content()
        if self.platform is not None:
            fields["platform"] = self.platform
        if self.follower_path is not None:
            where = {"absolute": self.follower_path}
            if path is not None:
                where = {"relative": os.path.relpath(self.follower_path, os.path.abspath(Path(path).parent)), **where}
            fields["follower_file"] = where
        if self.origin is not None:
            fields["origin"] = self.origin
        if self.analysis is not None:
            fields["analysis"] = self.analysis
        return json.dumps(fields, indent=1)

    def save(self, path: Path) -> Path:
        """Write atomically (no half-written case is ever left)."""
        return files.atomic_write_text(path, self.to_json(path))

    @classmethod
    def load(cls, path: Path) -> Case:
        """Read a case file, with a clear error for anything that is not one (`check_content`): a case is
        data from elsewhere, so every field is checked before it reaches the simulator."""
        path = Path(path)
        if not path.is_file():
            raise CaseError(f"case file {str(path)!r} does not exist")
        size = path.stat().st_size
        if size > MAX_CASE_BYTES:
            raise CaseError(f"{str(path)!r} is {size / 2**20:.0f} MiB, larger than any case file "
                            f"({MAX_CASE_BYTES / 2**20:.0f} MiB at most)")
        try:  # UTF-8, nesting depth and string lengths bounded (`mjarl.reading`)
            d = reading.read_json(path, "case file", max_bytes=MAX_CASE_BYTES)
        except reading.DataFileError as exc:
            raise CaseError(f"{str(path)!r} is not a case file ({_short(exc)})") from None
        if not isinstance(d, dict) or d.get("format") not in FORMATS:
            raise CaseError(f"{str(path)!r} is not a {FORMAT} case file")
        try:
            if not isinstance(d["spec"], dict):
                raise TypeError(f"spec must be an object, got {d['spec']!r}")
            spec_fields = {k: tuple(v) if isinstance(v, list) else v for k, v in d["spec"].items()}
            case = cls(
                spec=TaskSpec(**spec_fields),
                follower=d["follower"],
                follower_sha256=d["follower_sha256"],
                friction=float(d["friction"]),
                start_state=np.array(d["start_state"], dtype=np.float64),
                lead_accel_mps2=np.array(d["lead_accel_mps2"], dtype=np.float64),
                collision_step=_integer(d["collision_step"], "collision_step"),
                collision_state_sha256=d["collision_state_sha256"],
                impact_speed_mps=float(d["impact_speed_mps"]),
                seed=_integer(d["seed"], "seed"),
                episode=_integer(d["episode"], "episode"),
                versions=_object(d["versions"], "versions"),
                adversary=_object(d.get("adversary"), "adversary", optional=True),
                analysis=_object(d.get("analysis"), "analysis", optional=True),
                geometry=_geometry(d.get("geometry")),
                platform=_object(d.get("platform"), "platform", optional=True),
                origin=_object(d.get("origin"), "origin", optional=True),
                **_follower_location(d.get("follower_file"), path),
                requirements=_requirements(d.get("requirements")),
                collided=d["format"] == FORMAT,
            )
            check_content(case)
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError, RecursionError) as exc:
            what = f"missing entry {exc}" if isinstance(exc, KeyError) else _short(exc)
            raise CaseError(f"{str(path)!r} is a corrupted case file: {what}") from exc
        return case


MAX_CASE_BYTES = 256 * 2**20
"""A case file larger than this is refused unread (the longest episode a task allows, MAX_EPISODE_STEPS
control steps, with the adversary's policy per step, takes about 70 MiB)."""


def _short(exc: BaseException, limit: int = 300) -> str:
    """An exception's message cut to one line of at most `limit` characters (a huge value named in it
    would otherwise fill the terminal)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _integer(value: object, name: str) -> int:
    """A case file's integer entry (a bool, a float or a string is refused)."""
    if not isinstance(value, int) or isinstance(value, bool):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return value


def _object(value: object, name: str, optional: bool = False) -> dict | None:
    """A case file's object entry (or None where `optional`)."""
    if value is None and optional:
        return None
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be an object, got {value!r}")
    return value


def check_content(case: Case) -> None:
    """Refuse (ValueError naming the entry and what was expected) a case whose entries are of the wrong
    type or out of range: the lead's commands finite and at most the task's episode steps (so a case
    cannot make a replay run for ever), the collision within them, finite friction, state and speed."""
    for name in ("follower", "collision_state_sha256"):
        if not isinstance(getattr(case, name), str):
            raise ValueError(f"{name} must be a string, got {getattr(case, name)!r}")
    if case.follower_sha256 is not None and not isinstance(case.follower_sha256, str):
        raise ValueError(f"follower_sha256 must be a string or null, got {case.follower_sha256!r}")
    if not (math.isfinite(case.friction) and 0.0 < case.friction <= 2.0):
        raise ValueError(f"friction must be in (0, 2], got {case.friction!r}")
    if not (math.isfinite(case.impact_speed_mps) and case.impact_speed_mps >= 0):
        raise ValueError(f"impact_speed_mps must be a finite speed >= 0, got {case.impact_speed_mps!r}")
    for name in ("start_state", "lead_accel_mps2"):
        values = getattr(case, name)
        if values.ndim != 1 or values.size == 0:
            raise ValueError(f"{name} must be a non-empty list of numbers, got shape {values.shape}")
        if not np.isfinite(values).all():
            first = int(np.flatnonzero(~np.isfinite(values))[0])
            raise ValueError(f"{name} must be finite, got {values[first]!r} at index {first}")
    steps = len(case.lead_accel_mps2)
    if steps > case.spec.episode_steps:
        raise ValueError(f"lead_accel_mps2 holds {steps} commands, more than the task's {case.spec.episode_steps} "
                         f"episode steps ({case.spec.episode_s:g} s of {case.spec.control_timestep_s:g} s)")
    if not 1 <= case.collision_step <= steps:
        raise ValueError(f"collision_step must be in [1, {steps}] (the lead's commands), got {case.collision_step}")
    if case.seed < 0 or case.episode < 0:
        raise ValueError(f"seed and episode must be >= 0, got {case.seed} and {case.episode}")


def _requirements(value: object) -> dict | None:
    """A case file's requirements, checked: {name: {"formula": str, "robustness": number}}, at most 100."""
    if value is None:
        return None
    if not isinstance(value, dict) or not 0 < len(value) <= 100:
        raise ValueError(f"requirements must be an object of 1 to 100 entries, got {_short(value, 120)}")
    for name, entry in value.items():
        if not (isinstance(entry, dict) and isinstance(entry.get("formula"), str)
                and isinstance(entry.get("robustness"), (int, float)) and not isinstance(entry["robustness"], bool)):
            raise ValueError(f"requirement {name!r} must be {{formula: string, robustness: number}}, got "
                             f"{_short(entry, 120)}")
    return value


def _geometry(value: object) -> dict | None:
    """A case file's batch geometry, checked: {"worlds": 1 <= N <= MAX_WORLDS, "row": 0 <= i < N}, or None.
    The world count is a resource request: a replay evaluates the follower on that many copies of the
    world each step (10^9 of them hung a replay at 2.3 GB), and no attack runs more than MAX_WORLDS."""
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ValueError(f"geometry must be an object, got {value!r}")
    worlds, row = value["worlds"], value["row"]
    if not (isinstance(worlds, int) and isinstance(row, int) and not isinstance(worlds, bool)
            and 1 <= worlds <= MAX_WORLDS and 0 <= row < worlds):
        raise ValueError(f"geometry must be 1 <= worlds <= {MAX_WORLDS} (the most worlds a run has) and "
                         f"0 <= row < worlds, got {_short(value, 120)}")
    return {"worlds": worlds, "row": row}


def _follower_location(value: object, case_path: Path) -> dict:
    """`follower_path` and `follower_looked` of a case file's "follower_file" entry: the file relative to
    the case file if it is there (the case and its follower moved together), else the absolute one."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ValueError(f"follower_file must be an object, got {value!r}")
    looked = []
    if value.get("relative") is not None:
        looked.append(os.path.normpath(os.path.join(os.path.abspath(case_path.parent), str(value["relative"]))))
    if value.get("absolute") is not None:
        looked.append(str(value["absolute"]))
    found = next((p for p in looked if Path(p).is_file()), looked[0] if looked else None)
    return {"follower_path": found, "follower_looked": tuple(looked)}
