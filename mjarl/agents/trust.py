"""The user's trust list: SHA-256s of follower files this user chose to run.

A case file or a run's config.json may name a follower file, and record its SHA-256; but a hash written
next to the file it vouches for proves nothing about who chose that file. A follower file named by a data
file therefore runs only if its bytes are on this list (`mjarl.agents.followers.check_recorded`). The list
grows when the user names a file (`--follower PATH`, `AttackConfig(follower=PATH)`, `suite.load` or
`gym.make` with `follower=PATH`), so that the user's own cases replay later, anywhere, without a flag;
`mjarl trust FILE` adds one by hand and `mjarl trust --list` shows them.

The list lives in `$MJARL_TRUST_FILE` if set, else `$XDG_CONFIG_HOME/mjarl/trusted.json`, else
`~/.config/mjarl/trusted.json`: {"format": FORMAT, "sha256": {hex: {"path": where it was named}}}. It is
only ever added to here, under an exclusive lock, and written atomically.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from collections.abc import Iterator
from pathlib import Path

from mjarl import files
from mjarl.errors import MjarlError
from mjarl.reading import DataFileError, parse_json, read_text, read_verified

FORMAT = "mjarl-trust/1"
ENV = "MJARL_TRUST_FILE"
"""The environment variable that relocates the trust list (tests point it into a temporary folder)."""


class TrustError(MjarlError):
    """A trust list that cannot be read or written."""


def trust_file() -> Path:
    """Where this user's trust list lives (see the module docstring)."""
    if os.environ.get(ENV):
        return Path(os.environ[ENV]).expanduser()
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "mjarl" / "trusted.json"


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes (`mjarl.reading.read_verified`'s: a loader checks the bytes it loads
    through that function, never this hash of an earlier read)."""
    return read_verified(path).sha256


def trusted() -> dict[str, dict]:
    """{sha256: {"path": ...}} of every trusted file; empty if there is no list yet."""
    path = trust_file()
    if not path.exists():
        return {}
    try:
        data = parse_json(read_text(path, "trust list", max_bytes=64 * 2**20), f"the trust list {str(path)!r}")
    except DataFileError as exc:
        raise TrustError(f"{exc}; fix or remove it") from None
    entries = data.get("sha256") if isinstance(data, dict) and data.get("format") == FORMAT else None
    if not isinstance(entries, dict):
        raise TrustError(f"the trust list {str(path)!r} is not a {FORMAT} file; fix or remove it")
    return {str(k): v if isinstance(v, dict) else {} for k, v in entries.items()}


def is_trusted(sha256: str) -> bool:
    """Whether a file with this SHA-256 is on the trust list."""
    return sha256 in trusted()


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive lock beside the list, so that two processes adding at once lose neither entry."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path.with_name(path.name + ".lock"), os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0),
                     0o600)
    except OSError as exc:
        raise TrustError(f"cannot write the trust list {str(path)!r}: {exc.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def add(file: str | Path) -> str:
    """Trust the bytes of `file` (a follower file the user named); returns their SHA-256. A file already
    on the list is not written again."""
    file = Path(file)
    if not file.is_file():
        raise TrustError(f"cannot trust {str(file)!r}: no such file")
    digest = file_sha256(file)
    if digest in trusted():
        return digest
    path = trust_file()
    with _locked(path):
        entries = trusted()
        if digest not in entries:
            entries[digest] = {"path": os.path.abspath(file)}
            files.atomic_write_text(path, json.dumps({"format": FORMAT, "sha256": entries}, indent=1) + "\n")
    return digest
