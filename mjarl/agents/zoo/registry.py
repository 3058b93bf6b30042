"""The zoo's registry: every zoo follower records its name, a one-line description and the factory that
makes a fresh one, through the `register` decorator (as dm_control's suite does with `SUITE.add`).

`mjarl.agents.followers.load` looks names up in `ZOO`, and `mjarl zoo` lists `describe()`, so a follower
is in the zoo once its module has run `register`. Adding one to mjarl is one module under
mjarl/agents/zoo/ (imported by the package's `__init__`) plus its section of docs/zoo.md:

    @register("my_acc", "one line: what it is and its weakness")
    @dataclasses.dataclass
    class MyACC:
        name: str = "my_acc"
        def reset(self, rows, rngs): ...
        def act(self, obs): ...

Registration is process-local: code outside mjarl (a test, a plug-in) may `register` a follower and
`unregister` it again.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Iterator, Mapping
from typing import Any, TypeVar

from mjarl.agents.controllers import FOLLOWERS
from mjarl.agents.learned import TRAINED
from mjarl.agents.zoo.common import ZooFollowerError

Factory = TypeVar("Factory", bound=Callable[..., Any])

NAME = re.compile(r"[a-z][a-z0-9_]*\Z")
"""What a zoo follower's name looks like: lower case, digits and `_` (never taken for a file or a factory)."""


@dataclasses.dataclass(frozen=True)
class ZooEntry:
    """One zoo follower as it registered."""

    name: str
    """What `load`, `--follower` and a task's `follower` name it by."""
    description: str
    """One line for `mjarl zoo`: what it is and its weakness."""
    factory: Callable[..., Any]
    """Makes a fresh follower (`reset`, `act`; keyword arguments are its config)."""


REGISTRY: dict[str, ZooEntry] = {}
"""Every registered zoo follower by name, in the order they registered (`mjarl zoo`'s order)."""


def register(name: str, description: str) -> Callable[[Factory], Factory]:
    """A decorator recording the class or function it decorates as zoo follower `name`, described by
    `description` (one line); it returns the factory unchanged. A name that is taken (by another zoo
    follower or a built-in one) or malformed, and a description that is empty or not one line, are
    refused."""
    if not isinstance(name, str) or not NAME.match(name):
        raise ZooFollowerError(f"a zoo follower's name is lower case letters, digits and '_', got {name!r}")
    if name in FOLLOWERS or name in TRAINED:
        raise ZooFollowerError(f"zoo follower name {name!r} is taken by a built-in follower")
    if not isinstance(description, str) or not description.strip() or "\n" in description:
        raise ZooFollowerError(f"zoo follower {name!r} needs a one-line description, got {description!r}")

    def add(factory: Factory) -> Factory:
        if not callable(factory):
            raise ZooFollowerError(f"zoo follower {name!r}: {type(factory).__name__} is not a factory")
        if name in REGISTRY:
            raise ZooFollowerError(f"zoo follower {name!r} is already registered "
                                   f"({REGISTRY[name].factory.__module__}): unregister it first")
        REGISTRY[name] = ZooEntry(name=name, description=description, factory=factory)
        return factory

    return add


def unregister(name: str) -> ZooEntry:
    """Remove zoo follower `name` from the registry and return its entry."""
    if name not in REGISTRY:
        raise ZooFollowerError(f"no zoo follower {name!r} is registered")
    return REGISTRY.pop(name)


class _Factories(Mapping[str, Callable[..., Any]]):
    """The registry seen as {name: factory}, live."""

    def __getitem__(self, name: str) -> Callable[..., Any]:
        return REGISTRY[name].factory

    def __iter__(self) -> Iterator[str]:
        return iter(REGISTRY)

    def __len__(self) -> int:
        return len(REGISTRY)

    def __repr__(self) -> str:
        return f"ZOO({', '.join(REGISTRY)})"


ZOO: Mapping[str, Callable[..., Any]] = _Factories()
"""The zoo's followers by name: each value makes a fresh follower (a live view of `REGISTRY`)."""


def describe() -> list[tuple[str, str]]:
    """(name, one line) of every zoo follower, for `mjarl zoo`."""
    return [(entry.name, entry.description) for entry in REGISTRY.values()]
