"""The built-in drivers of several arenas asked at once: an `ArenaPack` step asks every arena's follower
for its commands, and followers that share a network (the same shipped weights) answer in one call.

A follower class opts in with a `batch_key` (followers with equal keys can act together) and its per-world
state named in `ROWS`: their `act` then runs once over the joined rows (`mjarl.sim.rows.join`), whose rows
must never mix, so that each member's reply is the same bytes as alone (the shipped IL and RL followers:
`mjarl.agents.learned`). A driver acting alone is the join of one. Every other driver, a user's follower
among them, acts alone, with the batch it always had (its replays depend on it).
"""

from __future__ import annotations

import contextlib

import numpy as np

from mjarl.agents.followers import GuardedFollower
from mjarl.sim import rows
from mjarl.sim.core import Observation


def replies(drivers: list, observations: list[Observation], joints: dict | None = None) -> list[np.ndarray]:
    """`[driver.act(obs) for ...]`, the drivers of one batch key in one call (a single driver, a run
    alone, is its own join: it acts as itself). `joints`: where the same drivers are asked step after
    step (an `ArenaPack`), a dict kept by the caller in which their joins are kept from call to call
    (`rows.Joint`: no join and scatter of their rows a step)."""
    if len(drivers) == 1:
        return [drivers[0].act(observations[0])]
    groups: dict[object, list[int]] = {}
    for i, driver in enumerate(drivers):
        inner = _inner(driver)
        key = getattr(inner, "batch_key", None) if rows.joinable(type(inner)) else None
        groups.setdefault(i if key is None else (type(inner), key), []).append(i)
    out: list = [None] * len(drivers)
    for members in groups.values():
        if len(members) == 1:  # a driver alone (a user's follower in a pack among them) acts as itself
            out[members[0]] = drivers[members[0]].act(observations[members[0]])
            continue
        inners = [_inner(drivers[i]) for i in members]
        counts = [len(observations[i].collision) for i in members]
        joint = _joint(joints, inners, counts)
        first = drivers[members[0]]
        with first.naming_errors() if isinstance(first, GuardedFollower) else contextlib.nullcontext():
            raw = joint.call("act", rows.join_fields([observations[i] for i in members]))
        for i, part in zip(members, rows.split(np.asarray(raw), counts), strict=True):
            driver = drivers[i]
            out[i] = driver.check(observations[i], part) if isinstance(driver, GuardedFollower) else part
    return out


def _joint(joints: dict | None, inners: list, counts: list[int]) -> rows.Joint:
    """The join of `inners` (of `counts` rows each): the one kept in `joints` for them, else a new one."""
    if joints is None:
        return rows.Joint(inners, counts)
    key = (tuple(map(id, inners)), tuple(counts))  # a kept Joint holds its members: their ids stay theirs
    joint = joints.get(key)
    if joint is None:
        joint = joints[key] = rows.Joint(inners, counts)
    return joint


def _inner(driver: object) -> object:
    return driver.inner if isinstance(driver, GuardedFollower) else driver
