"""The built-in drivers of several arenas asked at once: an `ArenaPack` step asks every arena's follower
for its commands, and followers that share a network (the same shipped weights) answer in one call.

A follower class opts in with a `batch_key` (followers with equal keys can act together) and a static
`act_together(members, observations)`; its rows must never mix, so that each member's reply is the same
bytes as its own `act` (the shipped IL and RL followers: `mjarl.agents.learned`). Every other driver, a
user's follower among them, acts alone, with the batch it always had (its replays depend on it).
"""

from __future__ import annotations

import contextlib

import numpy as np

from mjarl.agents.followers import GuardedFollower
from mjarl.sim.core import Observation


def act_together(drivers: list, observations: list[Observation]) -> list[np.ndarray]:
    """`[driver.act(obs) for ...]`, the drivers that can act together in one call per batch key."""
    replies: list = [None] * len(drivers)
    groups: dict[tuple, list[int]] = {}
    for i, driver in enumerate(drivers):
        inner = driver.inner if isinstance(driver, GuardedFollower) else driver
        key = getattr(inner, "batch_key", None)
        if key is not None:
            groups.setdefault((type(inner), key), []).append(i)
    for (kind, _), members in groups.items():
        if len(members) < 2:
            continue
        inners = [drivers[i].inner if isinstance(drivers[i], GuardedFollower) else drivers[i] for i in members]
        first = drivers[members[0]]
        with first.naming_errors() if isinstance(first, GuardedFollower) else contextlib.nullcontext():
            raws = kind.act_together(inners, [observations[i] for i in members])
        for i, raw in zip(members, raws, strict=True):
            driver = drivers[i]
            replies[i] = driver.check(observations[i], raw) if isinstance(driver, GuardedFollower) else raw
    return [drivers[i].act(observations[i]) if reply is None else reply for i, reply in enumerate(replies)]
