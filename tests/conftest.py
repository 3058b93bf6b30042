"""Shared fixtures: a physics-test spec that lets both cars use the whole verified speed range."""

import dataclasses

import numpy as np
import pytest

from mjarl import suite
from mjarl.core import EpisodeStart, WorldBatch

# Every physics setting a task can select: the physics tests run on each.
PHYSICS_TIMESTEPS_S = sorted({suite.get_spec(d, t).physics_timestep_s for d, t in suite.ALL_TASKS})


@pytest.fixture(scope="session", params=PHYSICS_TIMESTEPS_S, ids=lambda dt: f"physics_{dt * 1000:g}ms")
def open_spec(request):
    """attack_17_30 with the lead speed limits opened to the physics' range (0 to 45 m/s), at each
    physics timestep that some task selects."""
    return dataclasses.replace(suite.get_spec("highway", "attack_17_30"), lead_speed_mps=(0.0, 45.0),
                               physics_timestep_s=request.param)


def make_worlds(spec, friction, speed_mps, gap_m=500.0):
    """A WorldBatch with one world per friction value, both cars at `speed_mps`, `gap_m` apart."""
    friction = np.asarray(friction, dtype=float)
    n = len(friction)
    worlds = WorldBatch(spec, n)
    worlds.reset(np.arange(n), EpisodeStart(friction=friction, speed_mps=np.broadcast_to(speed_mps, n).copy(),
                                            gap_m=np.broadcast_to(gap_m, n).astype(float).copy()))
    return worlds
