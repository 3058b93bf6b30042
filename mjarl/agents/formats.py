"""Follower formats beyond mjarl's own: torch modules (objects, TorchScript, a class with a state dict or
safetensors file), ONNX files through onnxruntime, and what an unsupported file is.

A tensor policy maps float32 (N, k) features to (N,) or (N, 1) desired accelerations, m/s^2. Its features
are the 4 of the paper, `[v_f, a_f, v_rel, t_h]` (`DEFAULT_INPUTS`), unless the model declares others
(`INPUTS` names them): with `?inputs=v_f,v_rel,t_h,gap` on its name, or a class attribute
`inputs = ("v_f", "v_rel", "t_h", "gap")` on an `nn.Module`. Nothing is guessed from a model's input width.

Names that carry arguments, `pkg.mod:factory?hidden=64&weights=w.safetensors`, are split by `split_args`:
each value is a JSON scalar where it parses as one (64, 0.5, true, null), else a string. The name, with its
arguments, is what a task spec, a run's card and a case record, so a replay calls the factory the same way.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import urllib.parse
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from mjarl.errors import MjarlError
from mjarl.sim.core import Observation

INPUTS = {
    "v_f": "follower_speed_mps",
    "a_f": "follower_accel_mps2",
    "v_rel": "relative_speed_mps",
    "t_h": "headway_s",
    "gap": "gap_m",
    "v_l": "lead_speed_mps",
    "a_l": "lead_accel_mps2",
}
"""Feature names a tensor follower may declare, and the `Observation` field each reads (SI units: m/s,
m/s^2, s, m). A field name itself (`gap_m`, `lead_speed_mps`) is accepted too. Road friction is not a
feature: a follower cannot measure it."""
DEFAULT_INPUTS = ("v_f", "a_f", "v_rel", "t_h")
"""The paper's 4 features, `Observation.agent_vector`'s order."""
ONNX_PIP = "pip install 'mjarl[onnx]'"
"""What installs onnxruntime, said when an ONNX follower is named without it."""
SAFETENSORS_PIP = "pip install 'mjarl[safetensors]'"

_MODULE = r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*"
FACTORY = re.compile(rf"^(?P<module>{_MODULE}):(?P<attr>{_MODULE})(?:@(?P<weights>.+))?$")
"""`package.module:factory`, optionally `@weights-file` (a state dict or safetensors file loaded into the
module the factory builds)."""


class FormatError(MjarlError):
    """A follower file or name of a form mjarl cannot run."""


def parse_value(text: str) -> object:
    """A factory argument's value: a JSON scalar where `text` parses as one, else the string itself."""
    try:
        value = json.loads(text)
    except ValueError:
        return text
    return value if value is None or isinstance(value, (bool, int, float, str)) else text


def split_args(name: str) -> tuple[str, dict[str, object]]:
    """'base?k=v&k2=v2' -> (base, {k: value}), values by `parse_value`; a name without '?' -> (name, {}).
    An existing file whose name holds a '?' is a file, not arguments."""
    base, mark, query = name.partition("?")
    if not mark or Path(name).is_file():
        return name, {}
    args: dict[str, object] = {}
    for part in query.split("&"):
        key, eq, value = part.partition("=")
        if not key or not eq:
            raise FormatError(f"follower {name!r}: argument {part!r} is not KEY=VALUE")
        if key in args:
            raise FormatError(f"follower {name!r}: argument {key!r} is given twice")
        args[urllib.parse.unquote(key)] = parse_value(urllib.parse.unquote(value))
    return base, args


def with_args(name: str, args: dict[str, object]) -> str:
    """`name` with the arguments `args` added (`--follower-arg KEY=VALUE`), in the form `split_args` reads;
    strings are written as given, other values as JSON."""
    if not args:
        return name
    base, have = split_args(name)
    for key in args:
        if key in have:
            raise FormatError(f"follower argument {key!r} is given twice (in {name!r} and as --follower-arg)")
    merged = {**have, **args}
    query = "&".join(f"{urllib.parse.quote(str(k), safe='')}="
                     f"{urllib.parse.quote(v if isinstance(v, str) else json.dumps(v), safe='/.,:-_')}"
                     for k, v in merged.items())
    return f"{base}?{query}"


def check_inputs(inputs: object, where: str) -> tuple[str, ...]:
    """Declared feature names (a comma-separated string or a sequence), checked against `INPUTS`."""
    names = tuple(s.strip() for s in inputs.split(",")) if isinstance(inputs, str) else tuple(inputs)  # type: ignore[arg-type]
    fields = set(INPUTS.values())
    for n in names:
        if n not in INPUTS and n not in fields:
            raise FormatError(f"{where}: input {n!r} is not one of {', '.join(INPUTS)} (or an Observation field "
                              f"such as gap_m)")
    if not names:
        raise FormatError(f"{where}: inputs must name at least one feature")
    return names


def features(obs: Observation, inputs: tuple[str, ...]) -> np.ndarray:
    """(N, len(inputs)) float32 features of `obs`, in the declared order."""
    if inputs == DEFAULT_INPUTS:
        return obs.agent_vector()
    return np.stack([np.asarray(getattr(obs, INPUTS.get(n, n)), dtype=np.float64) for n in inputs],
                    axis=1).astype(np.float32)


def module_sha256(module: Any) -> str:
    """SHA-256 of an `nn.Module`'s state dict: every entry's name, dtype, shape and bytes, in key order.
    Two modules with equal weights have equal hashes, whatever file (if any) they came from."""
    digest = hashlib.sha256()
    for key, tensor in sorted(module.state_dict().items()):
        array = tensor.detach().cpu().contiguous().numpy()
        digest.update(f"{key}|{array.dtype.str}|{array.shape}|".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


class TorchModuleFollower:
    """A stateless torch module on declared features (`DEFAULT_INPUTS` unless it says otherwise), run
    without gradients. Its card records the SHA-256 of its weights (`module_sha256`) unless a file's is
    given."""

    def __init__(self, module: Any, name: str, inputs: object = None, sha256: str | None = None) -> None:
        import torch

        self.module = module.eval() if hasattr(module, "eval") else module
        declared = inputs if inputs is not None else getattr(module, "inputs", None)
        self.inputs = check_inputs(declared, f"follower {name!r}") if declared is not None else DEFAULT_INPUTS
        self.name = name
        self.card: dict[str, Any] = {"sha256": sha256 or module_sha256(module),
                     **({"inputs": list(self.inputs)} if self.inputs != DEFAULT_INPUTS else {})}
        self._torch = torch

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Stateless: nothing to reset."""

    def act(self, obs: Observation) -> np.ndarray:
        """Run the module on the batch's features."""
        with self._torch.no_grad():
            out = self.module(self._torch.from_numpy(features(obs, self.inputs)))
        return np.asarray(out.detach().cpu().numpy(), dtype=np.float64)


class OnnxFollower:
    """An ONNX model run by onnxruntime on one CPU thread (a thread count is a batch split too): its first
    input takes float32 (N, k) features (`DEFAULT_INPUTS` unless `inputs` declares others), its first
    output is (N,) or (N, 1) accelerations. The batch axis must be dynamic."""

    def __init__(self, path: str | Path, sha256: str, inputs: object = None, data: bytes | None = None) -> None:
        try:
            import onnxruntime as ort
        except ImportError:
            raise FormatError(f"follower file {str(path)!r} is an ONNX model, which needs onnxruntime: "
                              f"{ONNX_PIP}") from None
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        options.log_severity_level = 3
        try:
            # from the bytes that were hashed (`data`), never from the path again (`mjarl.reading`)
            self.session = ort.InferenceSession(data if data is not None else str(path), options,
                                                providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for bad models
            raise FormatError(f"follower file {str(path)!r} is not a loadable ONNX model: "
                              f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        self.inputs = check_inputs(inputs, f"follower {str(path)!r}") if inputs is not None else DEFAULT_INPUTS
        first = self.session.get_inputs()[0]
        self.input_name = first.name
        self.name = Path(path).name
        shape = list(getattr(first, "shape", None) or [])
        if shape and isinstance(shape[0], int) and shape[0] >= 0:
            # a fixed batch axis fails at the first act() with onnxruntime's multi-line shape error
            raise FormatError(f"follower file {str(path)!r} is an ONNX model with a fixed batch size of {shape[0]}: "
                              f"export it with dynamic_axes={{{first.name!r}: {{0: 'batch'}}}} (torch.onnx.export) "
                              "so that it takes any number of worlds")
        self.card = {"sha256": sha256, **({"inputs": list(self.inputs)} if self.inputs != DEFAULT_INPUTS else {})}

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Stateless: nothing to reset."""

    def act(self, obs: Observation) -> np.ndarray:
        """The model's first output on the batch's features."""
        out = self.session.run(None, {self.input_name: features(obs, self.inputs)})[0]
        return np.asarray(out, dtype=np.float64)


def load_weights(path: Path, data: bytes | None = None) -> dict:
    """A state dict from a `.safetensors` file or a `torch.save(state_dict)` file (loaded with
    `weights_only=True`: never unpickling code), from `data`, the file's bytes as read and hashed once
    (`mjarl.reading.read_verified`); None reads `path`."""
    data = Path(path).read_bytes() if data is None else data
    if kind_of(path, data) == "safetensors":
        try:
            from safetensors.torch import load as load_bytes
        except ImportError:
            raise FormatError(f"weights file {str(path)!r} is a safetensors file, which needs the safetensors "
                              f"package: {SAFETENSORS_PIP}") from None
        try:
            return dict(load_bytes(data))
        except Exception as exc:  # safetensors raises SafetensorError for a damaged header
            raise FormatError(f"weights file {str(path)!r} is not a readable safetensors file: {exc}") from None
    import torch

    try:
        state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # an unpickling error for anything but tensors and containers
        raise FormatError(f"weights file {str(path)!r} is not a state dict (torch.save(model.state_dict())) "
                          f"loadable with weights_only=True: {str(exc).splitlines()[0]}") from None
    if not (isinstance(state, dict) and all(isinstance(v, torch.Tensor) for v in state.values())):
        raise FormatError(f"weights file {str(path)!r} holds a {type(state).__name__}, not a state dict of tensors")
    return state


def _zip_kind(data: bytes) -> str:
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            names = z.namelist()
    except zipfile.BadZipFile:  # a damaged (truncated) torch archive: torch.jit.load says what is wrong
        return "torchscript"
    if any(n.endswith("constants.pkl") for n in names) or any("/code/" in n for n in names):
        return "torchscript"
    return "torch-save" if any(n.endswith("data.pkl") for n in names) else "unknown"


def kind_of(path: Path, data: bytes | None = None) -> str:
    """What a follower file is, from its bytes `data` (None: read from `path`; `.onnx` from its suffix:
    protobuf has no magic): "torchscript", "torch-save" (a `torch.save` zip: a state dict or a pickled
    object), "pickle", "safetensors", "onnx", or "unknown"."""
    if data is None:
        data = Path(path).read_bytes()
    head = data[:16]
    kind = "unknown"
    if head.startswith(b"PK"):
        kind = _zip_kind(data)
    elif head[:1] == b"\x80":
        kind = "pickle"
    elif len(head) >= 9 and head[8:9] == b"{" and 0 < int.from_bytes(head[:8], "little") < 100_000_000:
        kind = "safetensors"  # an 8-byte little-endian header length, then the JSON header
    elif path.suffix.lower() == ".onnx":
        kind = "onnx"
    return kind


def unsupported(path: Path, kind: str, data: bytes | None = None) -> FormatError:
    """The one-line refusal of a follower file that is not runnable by itself, saying what it is and which
    form works (`data`: its bytes, as read once)."""
    p = str(path)
    if kind == "torch-save":
        try:
            load_weights(path, data)
        except FormatError:
            return FormatError(f"follower file {p!r} is a pickled Python object (torch.save of a module), which "
                               "mjarl does not unpickle: save it with torch.jit.save or torch.onnx.export, or save "
                               "its state_dict and name its class: package.module:Class@" + path.name)
        return FormatError(f"follower file {p!r} is a state dict (weights without code): name the class it "
                           f"belongs to, package.module:Class@{path.name}")
    if kind == "safetensors":
        return FormatError(f"follower file {p!r} is a safetensors file (weights without code): name the class "
                           f"it belongs to, package.module:Class@{path.name}")
    if kind == "pickle":
        return FormatError(f"follower file {p!r} is a Python pickle, which mjarl does not unpickle (it would run "
                           "code from data): save a TorchScript (.pt), ONNX (.onnx) or state dict with its class")
    return FormatError(f"follower file {p!r} is none of the forms mjarl runs: a TorchScript module "
                       "(torch.jit.save), an ONNX model (.onnx), weights written by mjarl train-follower, or a "
                       "state dict/.safetensors named with its class as package.module:Class@FILE")
