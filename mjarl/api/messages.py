"""The Python API's refusals in Python's words: the library below it says what a command line user types
(`--follower NAME`, `--trust-follower`, `mjarl trust FILE`), and a caller in Python needs the argument of
the function it called (`follower=`, `trust=True`) instead."""

from __future__ import annotations

import functools
import re
from collections.abc import Callable
from typing import Any, TypeVar

from mjarl.errors import MjarlError

F = TypeVar("F", bound=Callable[..., Any])

_PHRASES = (
    (re.compile(r"run `mjarl trust ([^`]+)` \(or name it with --follower, or pass --trust-follower\)"),
     r"pass trust=True, or follower=PATH to name it yourself (mjarl.agents.trust.add('\1') trusts it for good)"),
    (re.compile(r"--follower (NAME|PATH)"), r"follower=\1"),
    (re.compile(r"--follower\b"), "follower="),
    (re.compile(r"--trust-follower\b"), "trust=True"),
)
"""Command-line advice and what it is in the API, applied in order (the longest phrase first)."""


def pythonic(message: str) -> str:
    """`message` with the command line's advice said as the API's arguments."""
    for pattern, replacement in _PHRASES:
        message = pattern.sub(replacement, message)
    return message


def speaks_python(function: F) -> F:
    """An API function whose `MjarlError`s (same type, one line) give Python's advice (`pythonic`)."""

    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return function(*args, **kwargs)
        except MjarlError as exc:
            text = pythonic(str(exc))
            if text == str(exc):
                raise
            try:
                again = type(exc)(text)
            except TypeError:  # an error type that takes other arguments: the message as it was
                raise exc from None
            raise again from None

    return wrapper  # type: ignore[return-value]
