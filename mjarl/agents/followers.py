"""The follower interface: any controller under test, batched, named on the command line.

A follower implements two methods (see `Follower`): `reset(rows, rngs)` at the start of episodes in the
worlds `rows`, and `act(obs)` which returns the desired acceleration in m/s^2 for every world, shape
(N,). Its output goes through the same longitudinal controller as every car's. Names that `load`
understands:

- `reference`: the built-in constant-time-headway controller (`mjarl.agents.controllers.ReferenceFollower`);
- `il`, `rl`: the shipped imitation-learning and RL followers (`mjarl/weights/`, trained by
  `mjarl train-follower`);
- the zoo's yardstick followers with documented weaknesses (`mjarl.agents.zoo.ZOO`, e.g. `acc_iso15622`);
- a path to weights that `mjarl train-follower` wrote (their card beside them names the kind), or to a
  copy of the shipped weights;
- a path to a TorchScript file (`*.pt`, `torch.jit.save`): a module mapping float32 (N, 4)
  `[v_f, a_f, v_rel, t_h]` to (N,) or (N, 1) desired accelerations, called without gradients;
  `path.pt@<sha256>` pins its hash;
- `package.module:factory`: an importable callable returning an object with `reset` and `act`, or a torch
  `nn.Module` on the 4 features; `package.module:Class@weights.safetensors` (or a `torch.save`d state
  dict) builds the module and loads the weights into it; `?key=value&...` passes arguments
  (`mjarl.agents.formats.split_args`), and `?inputs=v_f,v_rel,t_h,gap` declares other features;
- a path to an ONNX file (`*.onnx`, through onnxruntime: `pip install 'mjarl[onnx]'`);
- `object:<label>[@<sha256>]`: a Python object (`AttackConfig(follower=obj)`, `gym.make(..., follower=obj)`,
  `suite.load(..., task_kwargs={"follower": obj})`): anything with `reset` and `act`, or an `nn.Module`.
  Its name (`object_name`, an `ObjectName` that carries the object) is what a task spec, a card and a case
  record (the object cannot live in a JSON file); as a plain string it loads only where the object was
  registered in this process (`register_object`, for forked workers); `@<sha256>` is its
  weights' hash (an `nn.Module`'s state dict, or its `card`'s "sha256"). A case of an object replays only
  when the user passes the object again (`replay(case, follower=obj)`): no code comes from data.

A follower named by a file rather than by the user (a case's, a campaign's) runs only if it is built in
or is a file whose bytes are on the user's trust list (`mjarl.agents.trust`, `check_recorded`): a hash the
data file records proves nothing about who chose the file. Naming a file yourself (`mjarl.agents.naming`:
the command line's `--follower PATH`, `mjarl.attack(PATH)`, `suite.load`/`gym.make` with `follower=PATH`)
trusts it; a `module:factory` is code, trusted only by naming it, never remembered. Building a config
(`AttackConfig(follower=PATH)`) is no naming: it writes nothing.

`GuardedFollower` wraps every loaded follower: a wrong output shape is an interface error and raises;
NaN or inf in a world is that follower's failure in that world, recorded in `failed`, and the world's
command becomes full braking so the benchmark goes on.

Files and `module:factory` names are built by `mjarl.agents.loaders`; `FollowerError` and the
interface checks live in `mjarl.agents.interface`, below both.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from mjarl.agents import formats, loaders, trust
from mjarl.agents.controllers import FOLLOWERS
from mjarl.agents.interface import FollowerError, FollowerFailed, has_interface, is_module, split_pin
from mjarl.agents.learned import TRAINED
from mjarl.agents.zoo import ZOO
from mjarl.sim import kernels
from mjarl.sim.core import Observation
from mjarl.sim.rows import grow_rows


@runtime_checkable
class Follower(Protocol):
    """A batched controller under test."""

    name: str

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """New episodes start in worlds `rows`; world rows[i] may draw randomness from rngs[i]."""

    def act(self, obs: Observation) -> np.ndarray:
        """Desired follower acceleration in every world, m/s^2, shape (N,)."""


file_sha256 = trust.file_sha256


OBJECT_PREFIX = "object:"
_OBJECTS: dict[str, tuple[object, object]] = {}
"""Follower objects registered in this process (`register_object`), by name: (the object, the follower
that runs it). Process-local by design: the one place an object can live, since a task spec is frozen
data and a case is JSON. Forked workers inherit it; spawned ones (Ray) do not."""


def is_object(name: str) -> bool:
    """Whether follower name `name` names a registered Python object (`register_object`)."""
    return name.startswith(OBJECT_PREFIX)


def _object_label(obj: object, label: str | None) -> str:
    text = label if label is not None else getattr(obj, "name", None)
    if not isinstance(text, str) or not text:
        text = type(obj).__name__
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def _adapt(obj: object, label: str):
    """The follower that runs `obj`: itself if it has reset/act, a `TorchModuleFollower` for a bare
    `nn.Module`; anything else is refused."""
    if has_interface(obj):
        return obj
    if is_module(obj):
        return formats.TorchModuleFollower(obj, label)
    raise FollowerError(f"a follower object must have reset(rows, rngs) and act(obs) or be a torch nn.Module "
                        f"mapping (N, 4) to (N,); got {type(obj).__name__}")


def _object_sha256(obj: object, adapted: object) -> str | None:
    card = getattr(adapted, "card", None) or getattr(obj, "card", None)
    if isinstance(card, dict) and isinstance(card.get("sha256"), str):
        return card["sha256"]
    return formats.module_sha256(obj) if is_module(obj) else None


class ObjectName(str):
    """The name of a follower object (`object:<label>[@<sha256>]`) that carries the object with it, so that
    a config, a task spec and an arena built from them run it without any process-wide registry: a config
    stays a value. It compares, hashes, prints and is written (JSON, cards, cases) as the plain name; a
    copy is itself (a follower's state is not the config's to copy), and a pickle is the plain name, which a
    forked worker finds in the registry its parent filled (`mjarl.agents.naming.register`)."""

    adapted: object
    obj: object

    def __new__(cls, name: str, obj: object, adapted: object) -> ObjectName:
        self = super().__new__(cls, name)
        self.obj, self.adapted = obj, adapted
        return self

    def __copy__(self) -> ObjectName:
        return self

    def __deepcopy__(self, memo: dict) -> ObjectName:
        return self

    def __reduce__(self) -> tuple:
        return str, (str(self),)


def object_name(obj: object, label: str | None = None) -> ObjectName:
    """The name of follower object `obj`, `object:<label>` or `object:<label>@<sha256>` where it has weights
    (see the module docstring), carrying the object; registers nothing. `label` defaults to its `name`
    attribute, else its class's name. An object that is no follower is refused (`FollowerError`)."""
    if isinstance(obj, str):
        raise FollowerError(f"a follower object is needed here, got the name {obj!r}")
    text = _object_label(obj, label)
    adapted = _adapt(obj, text)
    sha = _object_sha256(obj, adapted)
    return ObjectName(OBJECT_PREFIX + text + (f"@{sha}" if sha else ""), obj, adapted)


def register_object(obj: object, label: str | None = None) -> str:
    """Register a follower object in this process and return its name (`object_name`): `load(name)` then
    runs the object in this process, from a plain string too (a forked worker's). Registering another
    object under the same name replaces the first: give objects that run side by side different labels.
    Only the edge (`mjarl.agents.naming`) and a user's own code call it; configs never do."""
    name = obj if isinstance(obj, ObjectName) else object_name(obj, label)
    _OBJECTS[str(name)] = (name.obj, name.adapted)
    return name


def name_of(follower: object) -> str:
    """A follower's name: a string as it is, an object's `object_name` (carrying it; registering nothing)."""
    return follower if isinstance(follower, str) else object_name(follower)


def _from_object(name: str):
    if isinstance(name, ObjectName):
        obj, adapted = name.obj, name.adapted
    elif name in _OBJECTS:
        obj, adapted = _OBJECTS[name]
    else:
        raise FollowerError(
            f"follower {name!r} is a Python object that is not registered in this process: pass the object "
            "itself (AttackConfig(follower=obj), replay(case, follower=obj)); on the command line name an "
            "importable package.module:factory instead")
    _, pin = split_pin(name)
    if pin is not None:
        now = _object_sha256(obj, adapted)
        if now != pin:
            raise FollowerError(f"follower {name!r}: its weights changed since it was named (SHA-256 now "
                                f"{(now or 'none')[:12]}...): pass the object again")
    return adapted


class RowInBatch:
    """A follower evaluated for one world as row `row` of a batch of `worlds`, the batch shape it saw in
    the attack that recorded a case: torch's CPU kernels (and those of any user model) may round a row
    computed among N differently from the same row alone. Every row is a copy of the one world; only row
    `row`'s output is kept. The inner follower is reset in all `worlds` rows, row `row` with the world's
    generator and the others with throwaway ones, so that its state has the recorded shape too."""

    def __init__(self, inner, worlds: int, row: int) -> None:
        if not (isinstance(worlds, int) and isinstance(row, int) and 0 <= row < worlds):
            raise FollowerError(f"a batch geometry needs 0 <= row < worlds, got row {row!r} of {worlds!r}")
        self.inner, self.worlds, self.row = inner, worlds, row
        self.name = getattr(inner, "name", type(inner).__name__)

    @property
    def card(self) -> dict | None:
        """The inner follower's card (its weights' SHA-256)."""
        return getattr(self.inner, "card", None)

    def reset(self, rows: np.ndarray, rngs) -> None:
        """Reset every row of the batch; the world (rows == [0]) is row `row`."""
        if len(rows) == 0:
            return
        mine = list(rngs)[0]
        spares = [np.random.Generator(np.random.PCG64(k)) for k in range(self.worlds)]
        self.inner.reset(np.arange(self.worlds), [mine if k == self.row else spares[k] for k in range(self.worlds)])

    def act(self, obs: Observation) -> np.ndarray:
        """The inner follower on `worlds` copies of the one world's observation; row `row` of its output."""
        batch = Observation(**{f: np.repeat(np.asarray(getattr(obs, f)), self.worlds, axis=0)
                               for f in (field.name for field in dataclasses.fields(obs))})
        out = np.asarray(self.inner.act(batch))
        if out.ndim == 0 or out.shape[0] != self.worlds:
            raise FollowerFailed(f"follower {self.name!r} returned shape {out.shape} for {self.worlds} worlds; "
                                f"expected ({self.worlds},) or ({self.worlds}, 1)")
        return out[self.row:self.row + 1]


class GuardedFollower:
    """Checks a follower's every output; see the module docstring.

    `failed[i]`: world i's follower returned NaN or inf in the current episode (the world then brakes
    fully). `clipped[i]`: control steps of the current episode in which world i's command lay outside
    `accel_range_mps2` (the task's follower limits, set by the arena), so the controller clipped it: a
    follower asking for 1e9 m/s^2 is noted, not silently tamed. An exception raised by the inner
    follower's `act` becomes a `FollowerError` naming it: `act` is batched, so the exception belongs to
    no single world, and carrying on would hide a broken follower behind recorded "failures"."""

    def __init__(self, inner, fallback_accel_mps2: float = -9.0,
                 accel_range_mps2: tuple[float, float] | None = None,
                 identity: FollowerIdentity | None = None):
        """`identity`: who it is (`load` resolves it; a follower wrapped by hand has none)."""
        self.inner = inner
        self.name = getattr(inner, "name", type(inner).__name__)
        self.fallback_accel_mps2 = fallback_accel_mps2
        self.accel_range_mps2 = accel_range_mps2
        self.failed = np.zeros(0, dtype=bool)
        self.clipped = np.zeros(0, dtype=np.int64)
        self.identity = identity

    def reset(self, rows: np.ndarray, rngs) -> None:
        """Reset the inner follower and clear the failure flags and clip counts of `rows`."""
        rows = np.asarray(rows)
        self.failed = grow_rows(self.failed, rows, False)
        self.failed[rows] = False
        self.clipped = grow_rows(self.clipped, rows, 0)
        self.clipped[rows] = 0
        self.inner.reset(rows, rngs)

    def act(self, obs: Observation) -> np.ndarray:
        """The inner follower's commands, validated; non-finite ones are failures."""
        try:
            raw = self.inner.act(obs)
        except Exception as exc:
            raise self._named(exc) from exc
        return self.check(obs, raw)

    @contextlib.contextmanager
    def naming_errors(self) -> Iterator[None]:
        """An exception of the inner follower's `act` (a bug or a crash in the follower under test) as a
        one-line `FollowerError` naming it (`mjarl.agents.batched` asks several at once under it too)."""
        try:
            yield
        except Exception as exc:
            raise self._named(exc) from exc

    def _named(self, exc: Exception) -> FollowerFailed:
        if isinstance(exc, FollowerFailed):
            return exc
        detail = str(exc).splitlines()[0] if str(exc) else ""
        return FollowerFailed(f"follower {self.name!r} raised {type(exc).__name__} in act(): {detail}")

    def check(self, obs: Observation, raw: object) -> np.ndarray:
        """`act`'s checks of the inner follower's reply `raw` to `obs` (`mjarl.agents.batched` asks the
        inner followers of several arenas at once, then each guard checks its own): one kernel call
        (`mjarl.sim.kernels.guard`) records the failures and clips and puts in the fallback."""
        n = len(obs.gap_m)
        accel = np.array(raw, dtype=np.float64)  # a copy: the fallback goes into it, never into the reply
        if accel.shape != (n,):
            if accel.shape != (n, 1):
                raise FollowerFailed(f"follower {self.name!r} returned shape {accel.shape} for {n} worlds; "
                                     f"expected ({n},) or ({n}, 1)")
            accel = accel.reshape(n)
        limits = self.accel_range_mps2
        count = limits is not None and len(self.clipped) >= n
        lo, hi = limits if limits is not None and count else (0.0, 0.0)
        if len(self.failed) < n:  # asked before it was reset for these worlds: no row to record a failure in
            bad = ~np.isfinite(accel)
            accel[bad] = self.fallback_accel_mps2
            return accel
        kernels.guard(accel, self.failed, self.clipped, float(lo), float(hi), float(self.fallback_accel_mps2), count)
        return accel


def file_name(name: str) -> str:
    """A follower name (`il`, `path/to/ts.pt`, `pkg.mod:factory`, ...) as one safe file or folder name:
    runs of characters other than letters, digits, `_`, `.` and `-` become `_`; a name that would be
    empty, `.`, `..` or hidden gets a leading `_`, so no name can climb out of a folder. The one helper
    wherever a follower's name becomes part of a path (campaign cells, cached drive tests)."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", name)
    if not safe or safe.startswith("."):
        safe = "_" + safe
    if len(safe) > 120:  # file systems allow 255 bytes; keep room for prefixes and a distinct tail
        safe = safe[:100] + "_" + hashlib.sha256(name.encode()).hexdigest()[:16]
    return safe


def builtin(name: str) -> bool:
    """Whether `name` is one of mjarl's own followers (code shipped with the package, safe to run)."""
    return name in FOLLOWERS or name in TRAINED or name in ZOO


_NAMED_CODE: set[str] = set()
"""`package.module:factory` names (arguments included) the user named in this process
(`mjarl.agents.naming.trust_named` adds them): code is trusted by naming it, never remembered across
processes, but a case this process's own attack found may replay here (`mjarl.replay(mjarl.attack(...))`)
without naming it again."""


def forget_named_code() -> None:
    """Forget the `module:factory` names named so far (`_NAMED_CODE`): each `mjarl` command starts as its
    own process would, also where tests call `mjarl.cli.main` in one process."""
    _NAMED_CODE.clear()


def check_recorded(name: str, recorded_sha256: str | None, where: str) -> str:
    """Refuse to run a follower that a file (a case, a run's card) names, unless the user has chosen it:
    a built-in name, or a follower file whose bytes are on the user's trust list (`mjarl.agents.trust`).
    A SHA-256 recorded with the name (`recorded_sha256`, a `path@<sha256>` pin) must match the file too,
    but never suffices: anything else would let the file choose the code that runs (`module:factory`, a
    planted TorchScript file). Returns the name to load it by: a file's pinned to the SHA-256 checked here
    (`pinned`), so that the loader refuses any other bytes renamed over the path in between (trust is in
    bytes, `mjarl.reading.read_verified`). The refusals name the command line's flags; the Python API
    says them as its own arguments (`mjarl.api.messages`)."""
    if builtin(name):
        return name
    if name in _NAMED_CODE:
        return name  # code the user named in this process: what a case of its own attack names
    name_it, path_it, trust_it = "--follower NAME", "--follower PATH", "--trust-follower"
    if is_object(name):
        raise FollowerError(
            f"{where} names the Python object follower {name!r}: mjarl does not run code a file chooses. Pass "
            f"the object again (replay(case, follower=obj)), or name a follower with {name_it}")
    file = file_of(name)
    _, pin = split_pin(formats.split_args(name)[0])
    if file is None:
        raise FollowerError(
            f"{where} names the follower {name!r}, which is not built in: mjarl does not run code a file "
            f"chooses. Name a follower yourself ({name_it}), or pass {trust_it} if you trust where the file "
            "came from"
        )
    path = file
    if not Path(path).is_file():
        raise FollowerError(f"{where} names the follower {name!r}: file not found. Name the file where it is now "
                            f"with {path_it}")
    digest = file_sha256(path)
    for expected in (pin, recorded_sha256):
        if expected is not None and digest != expected:
            raise FollowerError(f"{where} names the follower file {path!r}, recorded with SHA-256 "
                                f"{expected[:12]}..., but the file has {digest[:12]}...: it was replaced. Name a "
                                f"follower yourself with {path_it}")
    if not trust.is_trusted(digest):
        how = f"run `mjarl trust {path}` (or name it with --follower, or pass --trust-follower)"
        raise FollowerError(
            f"{where} names the follower file {path!r} (SHA-256 {digest[:12]}...), which you have not trusted: "
            f"a hash a data file records proves nothing about who chose it. If you trust it, {how}"
        )
    return pinned(name, digest)


def pinned(name: str, digest: str) -> str:
    """Follower file name `name` (`path`, `path@<sha256>`, `path?inputs=...`) pinned to `digest`: its
    loader reads the file once and refuses bytes with any other SHA-256."""
    base, _ = formats.split_args(name)
    path, _ = split_pin(base)
    return f"{path}@{digest}{name[len(base):]}"


def file_of(name: str) -> str | None:
    """The file a follower name names (`path`, `path@<sha256>`, `path?inputs=...`), without its pin and
    arguments; None for a built-in follower, a registered object or a `package.module:factory` (code,
    whatever files its arguments name). A dotted module is never taken for a file unless a file of that
    name exists."""
    if builtin(name) or is_object(name):
        return None
    base, _ = formats.split_args(name)
    path, _ = split_pin(base)
    if Path(path).is_file():
        return path
    if formats.FACTORY.match(path) or not Path(path).suffix:
        return None
    return path


KINDS = ("builtin", "file", "factory", "object")
"""What a follower name names (`FollowerIdentity.kind`): mjarl's own follower (a controller, the shipped
weights, the zoo), a follower file, a `package.module:factory`, or a Python object."""


@dataclasses.dataclass(frozen=True)
class FollowerIdentity:
    """Who a loaded follower is: resolved once, where `load` parses its name, and passed on (a run's
    recorder, a case, a replay), so that no consumer parses the name again."""

    name: str
    """The name it was loaded by (a task spec's `follower`: `il`, `path.pt@<sha256>`, `pkg.mod:factory`,
    an object's `ObjectName`)."""
    label: str
    """What it calls itself (its `name` attribute, e.g. `il@<sha256 prefix>` or a file's name): the
    `follower` a case and a run's summary print."""
    kind: str
    """One of `KINDS`."""
    file: str | None
    """The absolute path of its file (a follower file, found when it loaded), else None: a case records it
    to find the file again after the case moved."""
    sha256: str | None
    """The SHA-256 of its weights (its card's), or None: a case records it, a replay compares it."""

    @property
    def batch_invariant(self) -> bool:
        """mjarl's own followers are numpy and batch-invariant by construction: their cases replay alone."""
        return self.kind == "builtin"

    def geometry(self, worlds: int, row: int) -> dict | None:
        """The batch geometry a case of this follower records for world `row` of `worlds`: None where it
        is batch-invariant, else {"worlds", "row"} (torch's kernels may round a row by its batch)."""
        return None if self.batch_invariant else {"worlds": int(worlds), "row": int(row)}

    def case_fields(self, worlds: int | None = None, row: int = 0) -> dict:
        """What a case (`mjarl.testing.case_file.Case`) records of this follower: its label, weights hash
        and file, and its batch geometry as row `row` of `worlds` (None: it ran in no batch to record)."""
        return {"follower": self.label, "follower_sha256": self.sha256, "follower_path": self.file,
                "geometry": None if worlds is None else self.geometry(worlds, row)}


def _identity(name: str, kind: str, guarded: GuardedFollower, sha256: str | None = None,
              path: str | None = None) -> GuardedFollower:
    """`guarded` with its identity (`FollowerIdentity`): the card's SHA-256 unless `sha256` (an object's
    pin), and the file `path` (`file_of(name)`, found once by `load`) made absolute."""
    card = getattr(guarded.inner, "card", None) or {}
    guarded.identity = FollowerIdentity(
        name=name, label=guarded.name, kind=kind,
        file=os.path.abspath(path) if path is not None and Path(path).is_file() else None,
        sha256=sha256 if kind == "object" else card.get("sha256"))
    return guarded


def load(name: object, **kwargs) -> GuardedFollower:
    """A follower by name (see the module docstring), guarded, with its `FollowerIdentity`; a follower object
    runs as itself (`object_name`), registering nothing."""
    name = name_of(name)
    if name in FOLLOWERS:
        return _identity(name, "builtin", GuardedFollower(FOLLOWERS[name](**kwargs)))
    if name in TRAINED:
        return _identity(name, "builtin", GuardedFollower(TRAINED[name]()))
    if name in ZOO:
        return _identity(name, "builtin", GuardedFollower(ZOO[name](**kwargs)))
    try:
        if is_object(name):
            return _identity(name, "object", GuardedFollower(_from_object(name)), split_pin(name)[1])
        path = file_of(name)
        if path is not None:
            return _identity(name, "file", GuardedFollower(loaders.from_path(name)), path=path)
        if ":" in name:
            return _identity(name, "factory", GuardedFollower(loaders.from_factory(name)))
    except formats.FormatError as exc:
        raise FollowerError(str(exc)) from None
    raise FollowerError(f"unknown follower {name!r}; use one of {sorted([*FOLLOWERS, *TRAINED])}, "
                        f"a zoo follower {sorted(ZOO)}, a TorchScript (*.pt) or ONNX (*.onnx) file, or "
                        "package.module:factory")
