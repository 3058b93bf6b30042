"""Reading the files mjarl did not write itself, or that someone may have edited: every data file (cases,
run and cell cards, weight cards, trust lists, task TOML) and every follower file.

A data file is input from elsewhere, so every number, string and level of nesting in it is a resource
request: `read_json` and `read_toml` refuse, in one line naming the file, bytes that are not UTF-8, text
that does not parse, nesting deeper than `MAX_DEPTH` (a 1000-deep array used to raise RecursionError)
and strings longer than `MAX_STRING`. Numbers are each reader's own to bound (`mjarl.testing.case_file`,
`mjarl.sim.spec`).

A follower file is code, and trust in it is trust in its bytes: `read_verified` reads the file once,
hashes those bytes and checks them against every SHA-256 the caller expects, and the loaders build the
follower from that same buffer (`torch.jit.load(io.BytesIO(data))`, an ONNX session from bytes,
`safetensors.torch.load(data)`, `torch.load(io.BytesIO(data), weights_only=True)`). Hashing a path and
then opening it again let a file renamed over it in between run instead (issue 30: 2 of 14 replays).
"""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import json
import tomllib
from pathlib import Path

from mjarl.errors import MjarlError

MAX_DEPTH = 64
"""The deepest nesting (arrays and objects, TOML tables) any data file of mjarl's may have: mjarl writes at
most 8 levels; a deeper file is refused before it can exhaust the recursion limit of a reader."""
MAX_STRING = 1 << 16
"""The longest string (key or value, in characters) a data file may hold: a follower name, a path and a
task description are far shorter; a megabyte "name" would be echoed into every line that names it."""
MAX_DATA_BYTES = 256 * 2**20
"""The largest data file read at all (the longest case a task allows is about 70 MiB)."""


class DataFileError(MjarlError):
    """A data file that cannot be read, is not UTF-8, does not parse or breaks a bound."""


def _oserror(path: Path, what: str, exc: OSError) -> DataFileError:
    """The one line for a file that cannot be opened (missing, a folder, a name too long, no permission)."""
    if exc.errno == errno.ENOENT:
        return DataFileError(f"{what} {str(path)!r} does not exist")
    if exc.errno == errno.ENAMETOOLONG:
        return DataFileError(f"{what} {str(path)[:200]!r}: file name too long (at most 255 bytes per component)")
    return DataFileError(f"cannot read {what} {str(path)!r}: {exc.strerror or exc}")


def read_bytes(path: str | Path, what: str = "file", max_bytes: int = MAX_DATA_BYTES) -> bytes:
    """The bytes of `path`, read once; a one-line `DataFileError` for a file that cannot be read or is
    larger than `max_bytes`."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise _oserror(path, what, exc) from None
    if len(data) > max_bytes:
        raise DataFileError(f"{what} {str(path)!r} is larger than {max_bytes / 2**20:.0f} MiB, more than any "
                            f"{what} holds")
    return data


def read_text(path: str | Path, what: str = "file", max_bytes: int = MAX_DATA_BYTES) -> str:
    """`read_bytes` decoded as UTF-8; bytes that are not UTF-8 are one line naming where they start."""
    data = read_bytes(path, what, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{what} {str(path)!r} is not UTF-8 text (byte {exc.start}: "
                            f"{data[exc.start:exc.start + 1]!r})") from None


def check_bounds(value: object, where: str, max_depth: int = MAX_DEPTH, max_string: int = MAX_STRING) -> None:
    """Refuse (`DataFileError`) a parsed document nested deeper than `max_depth` or holding a string longer
    than `max_string`. Iterative, so that the check itself cannot overflow the stack."""
    stack: list[tuple[object, int]] = [(value, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, str):
            if len(node) > max_string:
                raise DataFileError(f"{where} holds a string of {len(node)} characters, more than {max_string}")
            continue
        if isinstance(node, dict):
            children = [*node.keys(), *node.values()]
        elif isinstance(node, list):
            if not any(isinstance(x, (str, dict, list)) for x in node):
                continue  # a list of numbers (a state, the lead's commands): nothing nested in it
            children = node
        else:
            continue
        if depth > max_depth:
            raise DataFileError(f"{where} is nested more than {max_depth} levels deep; no mjarl file is")
        stack.extend((child, depth + 1) for child in children)


def parse_json(text: str, where: str, max_depth: int = MAX_DEPTH) -> object:
    """JSON `text` parsed and bounded (`check_bounds`), or a one-line `DataFileError` naming `where`."""
    try:
        value = json.loads(text)
    except RecursionError:
        raise DataFileError(f"{where} is nested more than {max_depth} levels deep; no mjarl file is") from None
    except ValueError as exc:  # JSONDecodeError, and int() of a 5000-digit number
        detail = " ".join(str(exc).split())[:200]
        raise DataFileError(f"{where} is not valid JSON ({detail})") from None
    check_bounds(value, where, max_depth)
    return value


def read_json(path: str | Path, what: str = "file", max_bytes: int = MAX_DATA_BYTES,
              max_depth: int = MAX_DEPTH) -> object:
    """A JSON data file: read once (`read_text`), parsed and bounded (`parse_json`); every failure is one
    line naming the file as `what`."""
    return parse_json(read_text(path, what, max_bytes), f"{what} {str(path)!r}", max_depth)


def read_toml(path: str | Path, what: str = "TOML file", max_bytes: int = 16 * 2**20,
              max_depth: int = MAX_DEPTH) -> dict:
    """A TOML data file: read once, parsed and bounded as `read_json`'s."""
    text = read_text(path, what, max_bytes)
    where = f"{what} {str(path)!r}"
    try:
        table = tomllib.loads(text)
    except RecursionError:
        raise DataFileError(f"{where} is nested more than {max_depth} levels deep; no mjarl file is") from None
    except (tomllib.TOMLDecodeError, ValueError) as exc:
        raise DataFileError(f"{where} is not valid TOML: {' '.join(str(exc).split())[:200]}") from None
    check_bounds(table, where, max_depth)
    return table


@dataclasses.dataclass(frozen=True)
class Verified:
    """A follower file's bytes as read once, and their SHA-256: what a loader builds the follower from."""

    path: Path
    data: bytes = dataclasses.field(repr=False)
    sha256: str


class VerifyError(MjarlError):
    """A follower file whose bytes are not the ones expected (replaced, damaged) or that cannot be read."""


def read_verified(path: str | Path, what: str = "follower file", **expected: str | None) -> Verified:
    """Read `path` once and check the SHA-256 of those bytes against every hash in `expected` (by what it
    is, as the refusal says it: `pinned=`, `recorded=`, `card=`; None: nothing expected): the one function
    every follower loader reads through, so that the bytes it loads are the bytes that were checked."""
    path = Path(path)
    try:
        data = read_bytes(path, what, max_bytes=4 * 2**30)
    except DataFileError as exc:
        raise VerifyError(str(exc)) from None
    digest = hashlib.sha256(data).hexdigest()
    for label, want in expected.items():
        if want is not None and digest != want:
            said = "its card says" if label == "card" else label
            raise VerifyError(f"{what} {str(path)!r} has SHA-256 {digest[:12]}..., {said} {str(want)[:12]}...: the "
                              "file is corrupted or was replaced")
    return Verified(path=path, data=data, sha256=digest)
