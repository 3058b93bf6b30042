"""Followers from files and code: weights with their card, copies of the shipped weights, TorchScript and
ONNX files (`from_path`), and `package.module:factory[@weights][?k=v&...]` (`from_factory`). The names and
what each form means are in `mjarl.agents.followers`, whose `load` calls these."""

from __future__ import annotations

import hashlib
import importlib
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mjarl.agents import formats
from mjarl.agents.interface import FollowerError, FollowerFailed, has_interface, is_module, split_pin
from mjarl.agents.learned import SHIPPED, TRAINED
from mjarl.agents.trust import file_sha256
from mjarl.reading import DataFileError, Verified, VerifyError, parse_json, read_verified
from mjarl.sim.core import Observation


class TorchScriptFollower:
    """A stateless TorchScript policy on `[v_f, a_f, v_rel, t_h]` (or the features `inputs` declares, see
    `mjarl.agents.formats`). Its card records the file's SHA-256 (cases carry it); `path.pt@<sha256>`
    refuses any other file."""

    def __init__(self, path: str | Path, pinned_sha256: str | None = None, inputs: object = None,
                 verified: Verified | None = None) -> None:
        import torch

        path = Path(path)
        if not path.is_file():
            raise FollowerError(f"follower file {str(path)!r} does not exist")
        verified = verified or verified_bytes(path, pinned_sha256)
        self.inputs = (formats.check_inputs(inputs, f"follower {str(path)!r}") if inputs is not None
                       else formats.DEFAULT_INPUTS)
        self.card = {"sha256": verified.sha256, **({"inputs": list(self.inputs)} if inputs is not None else {})}
        try:  # from the bytes that were hashed, never from the path again (`mjarl.reading`)
            self.module = torch.jit.load(io.BytesIO(verified.data), map_location="cpu").eval()
        except Exception as exc:  # torch raises RuntimeError subclasses of many kinds for bad files
            raise FollowerError(f"follower file {str(path)!r} is not a loadable TorchScript module: "
                                f"{str(exc).splitlines()[0]}") from None
        self.name = path.name
        self._torch = torch

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Stateless: nothing to reset."""

    def act(self, obs: Observation) -> np.ndarray:
        """Run the module on the batch of observations."""
        with self._torch.no_grad():  # `forward` itself: a module loaded here has no Python hooks to run
            out = self.module.forward(self._torch.from_numpy(formats.features(obs, self.inputs)))
        return out.detach().numpy().astype(np.float64)  # a module may return a view of a parameter


def verified_bytes(path: Path, pinned_sha256: str | None, what: str = "follower file") -> Verified:
    """The bytes of follower file `path`, read once, refused where their SHA-256 is not `pinned_sha256`
    (`mjarl.reading.read_verified`): what every loader here builds its follower from."""
    try:
        return read_verified(path, what, pinned=pinned_sha256)
    except VerifyError as exc:
        raise FollowerError(str(exc)) from None


def _file_hashes(args: dict[str, object]) -> dict[str, str]:
    """SHA-256 of every factory argument that names an existing file (weights, configs): recorded in the
    follower's card, so that a case says which bytes its follower was built from."""
    return {k: file_sha256(v) for k, v in args.items() if isinstance(v, str) and Path(v).is_file()}


def _import_factory(name: str, module_name: str, attr: str) -> Callable[..., Any]:
    try:
        factory: object = importlib.import_module(module_name)
    except ImportError as exc:
        raise FollowerError(f"cannot import follower factory {name!r}: {exc}") from None
    except Exception as exc:  # the module's own code raised while it imported: the follower failed
        raise FollowerFailed(f"follower factory {name!r}: importing {module_name!r} raised {type(exc).__name__}: "
                             f"{_first_line(exc)}") from exc
    try:
        for part in attr.split("."):
            factory = getattr(factory, part)
    except AttributeError:
        raise FollowerError(f"cannot import follower factory {name!r}: module {module_name!r} has no {attr!r}") \
            from None
    if not callable(factory):
        raise FollowerError(f"follower factory {name!r} is a {type(factory).__name__}, not a callable")
    return factory


def _first_line(exc: BaseException) -> str:
    """An exception's message as one line of at most 300 characters."""
    text = " ".join(str(exc).split())
    return text[:297] + "..." if len(text) > 300 else text


def _load_weights_into(name: str, module: object, attr: str, weights: str) -> str:
    """Load the state dict or safetensors file `weights` into the module `attr` built; its SHA-256."""
    if not is_module(module):
        raise FollowerError(f"follower {name!r}: {attr} built a {type(module).__name__}, not a torch "
                            f"nn.Module to load the weights {weights!r} into")
    path = Path(weights)
    if not path.is_file():
        raise FollowerError(f"follower {name!r}: weights file {weights!r} does not exist")
    verified = verified_bytes(path, None, "weights file")
    try:
        module.load_state_dict(formats.load_weights(path, verified.data))  # type: ignore[attr-defined]
    except RuntimeError as exc:  # missing or unexpected keys, wrong shapes
        first = " ".join(str(exc).split())
        raise FollowerError(f"follower {name!r}: the weights {weights!r} do not fit {attr}: "
                            f"{first[:200]}") from None
    return verified.sha256


def _combined(hashes: dict[str, str]) -> str:
    """One SHA-256 for the files a factory's arguments name."""
    if len(hashes) == 1:
        return next(iter(hashes.values()))
    return hashlib.sha256(json.dumps(hashes, sort_keys=True).encode()).hexdigest()


def from_factory(name: str) -> object:
    """A follower from `package.module:factory[@weights][?k=v&...]` (see the module docstring)."""
    base, args = formats.split_args(name)
    match = formats.FACTORY.match(base)
    if match is None:
        raise FollowerError(f"follower {name!r} is not package.module:factory (a dotted module, ':', a name)")
    attr, weights = match["attr"], match["weights"]
    inputs = args.pop("inputs", None)
    factory = _import_factory(name, match["module"], attr)
    try:
        follower = factory(**args)
    except TypeError as exc:
        if not args:
            raise FollowerFailed(f"follower factory {name!r} raised TypeError: {_first_line(exc)}") from exc
        raise FollowerError(f"follower factory {name!r} does not take the arguments {sorted(args)}: {exc}") \
            from None
    except Exception as exc:  # the user's factory raised: the follower under test failed, not the input
        raise FollowerFailed(f"follower factory {name!r} raised {type(exc).__name__}: {_first_line(exc)}") from exc
    hashes = _file_hashes(args)
    sha = _load_weights_into(name, follower, attr, weights) if weights is not None else None
    if not has_interface(follower):
        if not is_module(follower):
            raise FollowerError(f"{name!r} returned {type(follower).__name__}, which lacks reset(rows, rngs) "
                                "and act(obs) and is not a torch nn.Module")
        wrapped = formats.TorchModuleFollower(follower, name, inputs=inputs,
                                              sha256=sha or (_combined(hashes) if hashes else None))
        if hashes:
            wrapped.card["files"] = hashes
        return wrapped
    if inputs is not None:
        raise FollowerError(f"follower {name!r}: inputs= declares the features of a torch module; "
                            f"{type(follower).__name__} has its own act(obs)")
    if not hasattr(follower, "name"):
        follower.name = name
    if hashes and getattr(follower, "card", None) is None:
        follower.card = {"sha256": _combined(hashes), "files": hashes}
    return follower


def _shipped_kind(digest: str) -> tuple[str, Path] | None:
    """(kind, file) of the shipped weights with this SHA-256, if any."""
    for card_path in sorted(SHIPPED.glob("*.json")):
        card = json.loads(card_path.read_text())
        if card.get("sha256") == digest and card.get("kind") in TRAINED:
            return card["kind"], card_path.with_suffix(".pt")
    return None


def from_path(name: str) -> object:
    """A follower from a file: weights with a card of a trained kind beside them (what `mjarl
    train-follower` writes), a copy of the shipped weights, a TorchScript module or an ONNX model; any
    other file is refused, saying what it is and which form works (`mjarl.agents.formats.unsupported`)."""
    base, args = formats.split_args(name)
    path, pin = split_pin(base)
    inputs = args.pop("inputs", None)
    if args:
        raise FollowerError(f"follower file {path!r} takes no arguments but inputs=, got {sorted(args)}")
    if not Path(path).is_file():
        raise FollowerError(f"follower file {path!r} does not exist")
    card_path = Path(path).with_suffix(".json")
    if inputs is None and card_path.is_file():
        kind = _card_kind(card_path)
        if kind in TRAINED:  # the card's hash and the pin are both checked on the bytes the weights load from
            return TRAINED[kind](path, expected_sha256=pin)
    verified = verified_bytes(Path(path), pin)
    if inputs is None:
        shipped = _shipped_kind(verified.sha256)
        if shipped is not None:
            return TRAINED[shipped[0]](shipped[1], expected_sha256=verified.sha256)
    kind = formats.kind_of(Path(path), verified.data)
    if kind == "torchscript":
        return TorchScriptFollower(path, pin, inputs=inputs, verified=verified)
    if kind == "onnx":
        return formats.OnnxFollower(path, verified.sha256, inputs=inputs, data=verified.data)
    raise formats.unsupported(Path(path), kind, verified.data)


def _card_kind(card_path: Path) -> object:
    """The "kind" a weights card beside a follower file names (None for a card that does not parse)."""
    try:
        card = parse_json(card_path.read_bytes().decode("utf-8"), f"card {str(card_path)!r}")
    except (DataFileError, OSError, UnicodeDecodeError):
        return None
    return card.get("kind") if isinstance(card, dict) else None
