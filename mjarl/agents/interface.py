"""The follower interface's error and the checks shared by `mjarl.agents.followers` (which documents the
interface) and the loaders under it (`mjarl.agents.loaders`)."""

from __future__ import annotations

from mjarl.errors import MjarlError


class FollowerError(MjarlError):
    """A follower that cannot be loaded or breaks the interface."""


class FollowerFailed(FollowerError):
    """The follower under test failed: its code raised (in `act`, `reset` or its factory), or it returned
    the wrong shape. Not bad input: the command line exits 4 for it (README, "Exit statuses"), so that CI
    tells a broken model from a found collision (1) and from a mistyped name (2)."""


def split_pin(name: str) -> tuple[str, str | None]:
    """'path.pt@<sha256>' -> (path, sha256); a name without a 64-hex pin -> (name, None)."""
    path, at, pin = name.rpartition("@")
    if at and len(pin) == 64 and all(c in "0123456789abcdef" for c in pin.lower()):
        return path, pin.lower()
    return name, None


def has_interface(obj: object) -> bool:
    """Whether `obj` has the follower interface's `reset` and `act`."""
    return callable(getattr(obj, "act", None)) and callable(getattr(obj, "reset", None))


def is_module(obj: object) -> bool:
    """Whether `obj` looks like a torch `nn.Module` (a state dict, parameters, callable)."""
    return callable(getattr(obj, "state_dict", None)) and callable(getattr(obj, "load_state_dict", None)) \
        and callable(obj) and hasattr(obj, "parameters")
