"""What every zoo follower shares: its error, the check of its config fields and of the worlds it acts in."""

from __future__ import annotations

import numpy as np

from mjarl.errors import ConfigError, MjarlError

G_MPS2 = 9.81
"""Standard gravity, m/s^2."""


class ZooFollowerError(MjarlError):
    """A zoo follower used against its interface (e.g. asked to act in worlds it was never reset for), or
    registered against the registry's rules (`mjarl.agents.zoo.register`)."""


def positive(owner: object, *names: str) -> None:
    """Refuse non-positive or non-finite config fields, naming the field and the value."""
    for name in names:
        value = getattr(owner, name)
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
            raise ConfigError(f"{type(owner).__name__}.{name} must be a positive number, got {value!r}")


def check_rows(state_rows: int, n: int, name: str) -> None:
    """A follower asked to act in worlds it was never reset for is misused: say so."""
    if n > state_rows:
        raise ZooFollowerError(
            f"follower {name!r} was asked to act in {n} worlds but reset for only {state_rows}: "
            "call reset(rows, rngs) for every world first"
        )
