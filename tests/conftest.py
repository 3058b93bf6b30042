"""Shared fixtures: a physics-test spec that lets both cars use the whole verified speed range."""

import dataclasses

import numpy as np
import pytest

from mjarl import suite
from mjarl.core import EpisodeStart, WorldBatch


@pytest.fixture(scope="session")
def open_spec():
    """attack_17_30 with the lead speed limits opened to the physics' range (0 to 45 m/s)."""
    return dataclasses.replace(suite.get_spec("highway", "attack_17_30"), lead_speed_mps=(0.0, 45.0))


def make_worlds(spec, friction, speed_mps, gap_m=500.0):
    """A WorldBatch with one world per friction value, both cars at `speed_mps`, `gap_m` apart."""
    friction = np.asarray(friction, dtype=float)
    n = len(friction)
    worlds = WorldBatch(spec, n)
    worlds.reset(np.arange(n), EpisodeStart(friction=friction, speed_mps=np.broadcast_to(speed_mps, n).copy(),
                                            gap_m=np.broadcast_to(gap_m, n).astype(float).copy()))
    return worlds
