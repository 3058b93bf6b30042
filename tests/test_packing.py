"""Packing: several runs on the rows of one Batch. Physics and follower actions must equal those of each
run alone, bit for bit, for the same lead commands; packed learners must reproduce themselves exactly."""

import numpy as np
import pytest

from mjarl import suite
from mjarl.episodes.arena import Arena, ArenaPack
from mjarl.errors import ConfigError, MjarlError

PACKED = [("il", (17.0, 30.0), 3, 4), ("rl", (12.0, 35.0), 5, 2), ("reference", (12.0, 30.0), 0, 3)]


def _spec(follower, speeds, episode_s=20.0):
    return suite.get_spec("highway", "attack_17_30", follower=follower, lead_speed_mps=speeds, episode_s=episode_s)


def test_packed_arenas_equal_the_arenas_alone_bit_for_bit():
    """Same lead commands into a pack of three different runs and into each run alone: identical MuJoCo
    states, follower commands, rewards and episode ends at every step, across episode restarts."""
    specs = [_spec(f, v) for f, v, _, _ in PACKED]
    counts = [n for *_, n in PACKED]
    seeds = [s for _, _, s, _ in PACKED]
    pack = ArenaPack(specs, counts, seeds)
    alone = [Arena(spec, n, seed=seed) for spec, n, seed in zip(specs, counts, seeds, strict=True)]
    for arena in [*pack.arenas, *alone]:
        arena.reset()
    rng = np.random.default_rng(7)
    for _ in range(600):  # 24 s: every world restarts at least once (episodes of 20 s)
        actions = [rng.uniform(-6, 2, n) for n in counts]
        packed_steps = pack.step(actions)
        for arena, packed, action in zip(alone, packed_steps, actions, strict=True):
            step = arena.step(action)
            np.testing.assert_array_equal(packed.follower_cmd_mps2, step.follower_cmd_mps2)
            np.testing.assert_array_equal(packed.reward, step.reward)
            np.testing.assert_array_equal(packed.truncated, step.truncated)
            ended = step.terminated | step.truncated
            for a in (arena, pack.arenas[alone.index(arena)]):
                a.reset_ended(ended)
        for packed_arena, arena in zip(pack.arenas, alone, strict=True):
            np.testing.assert_array_equal(packed_arena.worlds.batch.state, arena.worlds.batch.state)
    assert all((a.episode_step < 500).all() for a in alone), "episodes restarted"


def test_pack_refuses_mixed_physics_and_stepping_alone():
    base = _spec("il", (17.0, 30.0))
    other = suite.get_spec("highway", "attack_17_30", physics_timestep_s=0.01)
    with pytest.raises(ConfigError, match="share the physics"):
        ArenaPack([base, other], [2, 2], [0, 1])
    pack = ArenaPack([base, base], [2, 3], [0, 1])
    pack.arenas[0].reset()
    before = pack.arenas[0].worlds.batch.state.copy()
    with pytest.raises(MjarlError, match="step together"):
        pack.arenas[0].step(np.zeros(2))
    with pytest.raises(MjarlError, match="step together"):
        pack.arenas[0].worlds.step(np.zeros(2), np.zeros(2))
    np.testing.assert_array_equal(pack.arenas[0].worlds.batch.state, before)


def test_inactive_members_stand_still():
    spec = _spec("il", (17.0, 30.0))
    pack = ArenaPack([spec, spec], [2, 2], [0, 1])
    for arena in pack.arenas:
        arena.reset()
    before = pack.arenas[1].worlds.batch.state.copy()
    pack.active[1] = False
    steps = pack.step([np.zeros(2), None])
    assert steps[1] is None
    np.testing.assert_array_equal(pack.arenas[1].worlds.batch.state, before)
    assert not np.array_equal(pack.arenas[0].worlds.batch.state[:, 0], before[:, 0]), "time advanced"
