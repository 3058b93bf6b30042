"""Packing: several runs on the rows of one Batch. Physics and follower actions must equal those of each
run alone, bit for bit, for the same lead commands; packed learners must reproduce themselves exactly."""

import numpy as np
import pytest
import torch

from mjarl import suite
from mjarl.episodes.arena import Arena, ArenaPack
from mjarl.errors import ConfigError, MjarlError

PACKED = [("il", (17.0, 30.0), 3, 4), ("rl", (12.0, 35.0), 5, 2), ("reference", (12.0, 30.0), 0, 3)]


def _spec(follower, speeds, episode_s=20.0):
    return suite.get_spec("highway", "attack_17_30", follower=follower, lead_speed_mps=speeds, episode_s=episode_s)


def _packed_and_alone(episode_s: float) -> tuple[ArenaPack, list[Arena], list[int]]:
    """`PACKED`'s runs in one pack and each alone, reset: (pack, arenas alone, world counts)."""
    specs = [_spec(f, v, episode_s) for f, v, _, _ in PACKED]
    counts = [n for *_, n in PACKED]
    seeds = [s for _, _, s, _ in PACKED]
    pack = ArenaPack(specs, counts, seeds)
    alone = [Arena(spec, n, seed=seed) for spec, n, seed in zip(specs, counts, seeds, strict=True)]
    for arena in [*pack.arenas, *alone]:
        arena.reset()
    return pack, alone, counts


def test_packed_arenas_equal_the_arenas_alone_bit_for_bit():
    """Same lead commands into a pack of three different runs and into each run alone: identical MuJoCo
    states, follower commands, rewards and episode ends at every step, across episode restarts."""
    pack, alone, counts = _packed_and_alone(episode_s=20.0)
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


def _fields(value) -> dict:
    """A Step's or an Observation's fields, nested ones flattened, as arrays."""
    import dataclasses

    out = {}
    for f in dataclasses.fields(value):
        item = getattr(value, f.name)
        out.update({f"{f.name}.{k}": v for k, v in _fields(item).items()} if dataclasses.is_dataclass(item)
                   else {f.name: np.asarray(item)})
    return out


def test_a_packs_joined_step_is_its_arenas_steps_end_to_end():
    """One kernel call ends a pack's step: each arena's step (observation included, every field) is what
    the arena alone gives, and `Steps.joined` is their join field by field; an arena standing still leaves
    no joined step."""
    from mjarl.sim import rows

    pack, alone, counts = _packed_and_alone(episode_s=0.6)  # 15 steps: episodes end and restart
    rng = np.random.default_rng(3)
    truncations = 0
    for _ in range(40):
        actions = [rng.uniform(-6, 2, n) for n in counts]
        steps = pack.step(actions)
        for step, arena, packed_arena, action in zip(steps, alone, pack.arenas, actions, strict=True):
            own = arena.step(action)
            fields = _fields(own)
            assert fields.keys() == _fields(step).keys()
            for name, value in _fields(step).items():
                np.testing.assert_array_equal(value, fields[name], err_msg=name)
            truncations += int(own.truncated.sum())
            for a in (arena, packed_arena):
                a.reset_ended(own.terminated | own.truncated)
        joined, expected = _fields(steps.joined), _fields(rows.join_fields(list(steps)))
        assert joined.keys() == expected.keys()
        for name, value in joined.items():
            np.testing.assert_array_equal(value, expected[name], err_msg=name)
    assert truncations >= sum(counts) * 2, "every world's episode ended and restarted"
    pack.active[1] = False
    steps = pack.step([np.zeros(counts[0]), None, np.zeros(counts[2])])
    assert steps[1] is None and steps.joined is None


def test_observation_fields_read_lazily_as_ever():
    """An observation made from one block of rows reads, copies, pickles and compares as one made field by
    field."""
    import copy
    import dataclasses
    import pickle

    from mjarl.sim.core import Observation
    from mjarl.sim.kernels import OBS_ROWS

    values = np.arange(3.0 * len(OBS_ROWS)).reshape(len(OBS_ROWS), 3)
    collision = np.array([False, True, False])
    lazy = Observation.of_rows(values, collision)
    eager = Observation(**dict(zip(OBS_ROWS, values.copy(), strict=True)), collision=collision.copy())
    for other in (lazy, pickle.loads(pickle.dumps(lazy)), copy.deepcopy(lazy), copy.copy(lazy)):
        for f in dataclasses.fields(Observation):
            np.testing.assert_array_equal(getattr(other, f.name), getattr(eager, f.name), err_msg=f.name)
    assert lazy.headway_s is lazy.headway_s  # made once, then kept
    np.testing.assert_array_equal(dataclasses.replace(lazy, friction=np.zeros(3)).friction, np.zeros(3))
    np.testing.assert_array_equal(lazy.worlds(1, 3).gap_m, eager.gap_m[1:3])
    np.testing.assert_array_equal(Observation.join_values([lazy, lazy.worlds(0, 1)]).lead_speed_mps,
                                  np.concatenate([eager.lead_speed_mps, eager.lead_speed_mps[:1]]))
    assert Observation.join_values([lazy, eager]) is None  # one made field by field: joined field by field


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


def _observations(n: int, seed: int):
    from mjarl.sim.core import Observation

    rng = np.random.default_rng(seed)
    speed, rel, gap = rng.uniform(15, 30, n), rng.uniform(-4, 2, n), rng.uniform(5, 60, n)
    return Observation(follower_speed_mps=speed, follower_accel_mps2=rng.uniform(-3, 2, n), relative_speed_mps=rel,
                       gap_m=gap, headway_s=gap / speed, lead_speed_mps=speed + rel,
                       lead_accel_mps2=rng.uniform(-6, 2, n), friction=np.full(n, 0.7), collision=np.zeros(n, bool))


@pytest.mark.parametrize("name", ["il", "rl"])
def test_followers_of_one_network_act_in_one_call_with_the_bytes_of_each_alone(name):
    """Three runs' followers of the same weights, 3, 1 and 2 worlds: one network call per step for all of
    them, and each one's replies and LSTM state the bytes of the same follower alone."""
    import copy

    from mjarl.agents import batched, learned

    sizes = [3, 1, 2]
    packed = [learned.TRAINED[name]() for _ in sizes]
    for f, n in zip(packed, sizes, strict=True):
        f.reset(np.arange(n), [None] * n)
    alone = [copy.deepcopy(f) for f in packed]
    calls = []
    forward = packed[0].forward
    packed[0].forward = lambda *a: calls.append(len(a[0])) or forward(*a)
    for step in range(3):
        obs = [_observations(n, 10 * step + k) for k, n in enumerate(sizes)]
        replies = batched.replies(packed, obs)
        for f, o, reply in zip(alone, obs, replies, strict=True):
            np.testing.assert_array_equal(reply, f.act(o))
        assert calls[-1] == sum(sizes)
    assert len(calls) == 3
    for f, a in zip(packed, alone, strict=True):
        for key in learned.TRAINED[name].ROWS:
            np.testing.assert_array_equal(getattr(f, key), getattr(a, key))


# --- attack runs in a pack -------------------------------------------------------------------------------
from mjarl.testing import methods  # noqa: E402
from mjarl.testing.attack import AttackConfig, AttackRun  # noqa: E402
from mjarl.testing.packing import AttackPack, plan  # noqa: E402

RUNS = [("il", (17.0, 30.0), 0), ("rl", (12.0, 35.0), 1), ("il", (12.0, 30.0), 2), ("rl", (17.0, 30.0), 3)]
"""Two runs of each shipped follower: packed, each pair acts in one network call (`mjarl.agents.batched`)."""


def _configs(adversary, episodes=6):
    return [AttackConfig(follower=f, lead_speed_mps=v, seed=s, episodes=episodes, worlds=3, episode_s=6.0,
                         checkpoint_every=2, adversary=adversary) for f, v, s in RUNS]


def _rows(folder):
    return (folder / "episodes.csv").read_text()


@pytest.mark.parametrize("adversary", ["paper", "a2c", "strong", "random", "scripted", "cem"])
def test_packed_runs_write_what_they_write_alone(tmp_path, adversary):
    configs = _configs(adversary)
    AttackPack([(c, tmp_path / f"packed_{i}") for i, c in enumerate(configs)]).run(progress=False)
    for i, c in enumerate(configs):
        AttackRun(c, tmp_path / f"alone_{i}").run(progress=False)
        assert _rows(tmp_path / f"packed_{i}") == _rows(tmp_path / f"alone_{i}")


@pytest.mark.parametrize("adversary", ["strong", "scripted"])
def test_packed_cycle_machines_act_in_one_call_per_step(tmp_path, monkeypatch, adversary):
    """The four runs' cycle machines step as one (`rows.join`): one `step_machines` call per control step
    over all 12 worlds, not one per run."""
    from mjarl.agents import strategies

    sizes = []
    real = strategies.step_machines
    monkeypatch.setattr(strategies, "step_machines", lambda view, *a: sizes.append(len(view)) or real(view, *a))
    configs = _configs(adversary, episodes=1)
    pack = AttackPack([(c, tmp_path / f"packed_{i}") for i, c in enumerate(configs)])
    pack.collect()
    assert sizes == [12] * methods.CHUNK_STEPS


def test_a_subclass_that_names_no_rows_of_its_own_steps_each_run_alone(tmp_path, monkeypatch):
    """A plug-in subclassing `strong` may read its settings in `act`: without a `ROWS` of its own its packed
    runs are not joined, and each run's machines step alone (3 worlds a call)."""
    from mjarl.agents import strategies
    from mjarl.testing.methods.strong import StrongAdversary, StrongConfig

    @methods.register("strong_sub", "strong, subclassed by a plug-in", settings=StrongConfig)
    class Sub(StrongAdversary):
        name = "strong_sub"

    sizes = []
    real = strategies.step_machines
    monkeypatch.setattr(strategies, "step_machines", lambda view, *a: sizes.append(len(view)) or real(view, *a))
    try:
        configs = _configs("strong_sub", episodes=1)
        AttackPack([(c, tmp_path / f"packed_{i}") for i, c in enumerate(configs)]).collect()
    finally:
        methods.unregister("strong_sub")
    assert sizes == [3] * (len(configs) * methods.CHUNK_STEPS)


def test_packed_strong_runs_of_different_requirements_write_what_they_write_alone(tmp_path, monkeypatch):
    """Strong runs of different objectives (two requirement sets, none, collision only) join their rows in
    one pack: each world is scored by its own run's objective (`searched`/`margin` rows), so every run's
    cycle scores and rows are those of the run alone, and the scores of a run with requirements are not
    those it gets without them (the objective did steer what it learns from)."""
    import collections
    import dataclasses

    from mjarl.agents import strategies
    from mjarl.testing.methods.strong import StrongAdversary
    from mjarl.testing.requirements import Requirement

    specs = [(Requirement("headway", "G[2,20](t_h >= 1.9)"),), (),
             (Requirement("fast", "G(v_f <= 30)"), Requirement("ttc", "G[1,20](ttc >= 4)")),
             (Requirement("crash", "G(collision < 0.5)"),)]
    configs = [dataclasses.replace(c, episode_s=40.0, episodes=6, requirements=r)
               for c, r in zip(_configs("strong"), specs, strict=True)]
    scores: dict = collections.defaultdict(list)
    real = StrongAdversary.cycle_scored

    def spy(self, rows, theta, tag, score):
        scores[self].append((rows.tolist(), score.tolist()))
        return real(self, rows, theta, tag, score)

    monkeypatch.setattr(StrongAdversary, "cycle_scored", spy)
    sizes = []
    machines = strategies.step_machines
    monkeypatch.setattr(strategies, "step_machines", lambda view, *a: sizes.append(len(view)) or machines(view, *a))
    pack = AttackPack([(c, tmp_path / f"packed_{i}") for i, c in enumerate(configs)])
    assert [r.adversary.objective.searches for r in pack.runs] == [True, False, True, False]
    pack.run(progress=False)
    assert sizes[: methods.CHUNK_STEPS] == [12] * methods.CHUNK_STEPS  # the four objectives' rows joined
    for i, c in enumerate(configs):
        alone = AttackRun(c, tmp_path / f"alone_{i}")
        alone.run(progress=False)
        assert scores[pack.runs[i].adversary] == scores[alone.adversary]
        assert _rows(tmp_path / f"packed_{i}") == _rows(tmp_path / f"alone_{i}")
    unaimed = AttackRun(dataclasses.replace(configs[0], requirements=()), tmp_path / "unaimed")
    unaimed.run(progress=False)
    assert scores[unaimed.adversary] != scores[pack.runs[0].adversary]


def test_packed_paper_runs_reproduce_and_resume_exactly(tmp_path):
    """Same pack twice: identical rows. A pack stopped after 3 collects and resumed: the same rows as the
    pack that ran through. A packed run's checkpoint resumes as a run alone."""
    configs = _configs("paper", episodes=9)
    for name in ("a", "b"):
        AttackPack([(c, tmp_path / f"{name}_{i}") for i, c in enumerate(configs)]).run(progress=False)
    stopped = [(c, tmp_path / f"c_{i}") for i, c in enumerate(configs)]
    assert AttackPack(stopped).run(progress=False, stop_after=3) is False
    assert AttackPack(stopped).run(progress=False) is True
    for i in range(len(configs)):
        assert _rows(tmp_path / f"a_{i}").count("\n") == 10  # header and 9 episodes
        assert _rows(tmp_path / f"a_{i}") == _rows(tmp_path / f"b_{i}") == _rows(tmp_path / f"c_{i}")
    alone = [(c, tmp_path / f"d_{i}") for i, c in enumerate(configs)]
    AttackPack(alone).run(progress=False, stop_after=3)
    run = AttackRun(configs[1], tmp_path / "d_1")  # the packed checkpoint, resumed alone
    assert run.updates == 3 and run.run(progress=False)
    assert _rows(tmp_path / "d_1") == _rows(tmp_path / "a_1"), "packed, stopped and resumed alone: the same rows"


@pytest.mark.parametrize("adversary", ["strong", "cem"])
def test_packed_stepped_runs_stopped_and_resumed_write_what_they_write_alone(tmp_path, adversary):
    """The joined rows a pack keeps from step to step (`rows.Joint`) survive a stop and a resume: the
    rows of a pack stopped after 3 collects and resumed are those of each run alone."""
    configs = _configs(adversary, episodes=9)
    stopped = [(c, tmp_path / f"c_{i}") for i, c in enumerate(configs)]
    assert AttackPack(stopped).run(progress=False, stop_after=3) is False
    assert AttackPack(stopped).run(progress=False) is True
    for i, c in enumerate(configs):
        AttackRun(c, tmp_path / f"alone_{i}").run(progress=False)
        assert _rows(tmp_path / f"c_{i}") == _rows(tmp_path / f"alone_{i}")


def test_packed_paper_learners_equal_learners_alone_bit_for_bit(tmp_path):
    """The stacked learners against each learner alone after the same collects: every weight, optimiser
    statistic, LSTM state and sampler state equal, bit for bit (rows and learners never mix)."""
    configs = _configs("paper", episodes=10**6)
    pack = AttackPack([(c, tmp_path / f"p_{i}") for i, c in enumerate(configs)])
    alone = [AttackRun(c, tmp_path / f"a_{i}") for i, c in enumerate(configs)]
    for _ in range(4):
        pack.collect()
        for run in alone:
            run.collect()
    for i, run in enumerate(alone):
        packed, own = pack.adversaries.members[i].state_dict()["agent"], run.adversary.state_dict()["agent"]
        assert packed.keys() == own.keys()
        for key in packed:
            a, b = packed[key], own[key]
            if isinstance(a, dict):
                assert all(torch.equal(a[k], b[k]) for k in a), key
            elif isinstance(a, list):
                assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True)), key
            else:
                assert (torch.equal(a, b) if isinstance(a, torch.Tensor) else a == b), key


def test_plan_groups_by_kind_and_fills_the_workers():
    paper = [AttackConfig(adversary="paper", seed=s) for s in range(24)]
    strong = [AttackConfig(adversary="strong", seed=s) for s in range(24)]
    packs = plan(paper + strong, jobs=2)
    assert sorted(len(p) for p in packs) == [12, 12, 12, 12]
    assert all(len({(paper + strong)[i].adversary for i in p}) == 1 for p in packs)
    assert [len(p) for p in plan(paper[:3], jobs=2)] == [2, 1]
    assert [len(p) for p in plan(paper[:20], jobs=1)] == [10, 10]
    assert [len(p) for p in plan(paper + paper[:16], jobs=2)] == [10, 10, 10, 10]  # the paper grid's 40
    assert [len(p) for p in plan(paper + paper[:16], jobs=64)] == [1] * 40
    with pytest.raises(ConfigError, match="pack size"):
        plan(paper, jobs=1, max_pack=0)


@pytest.mark.parametrize("adversary", ["paper", "strong"])
def test_a_pack_on_several_threads_writes_what_its_runs_write_alone(tmp_path, adversary):
    """A pack's Batch on several MuJoCo threads: each world steps from its own state, so the runs' bytes are
    those alone (what a plan that gives packs cores as threads would rest on; docs/performance.md, issue 32)."""
    configs = _configs(adversary, episodes=4)
    AttackPack([(c, tmp_path / f"packed_{i}") for i, c in enumerate(configs)], nthread=2).run(progress=False)
    for i, c in enumerate(configs):
        AttackRun(c, tmp_path / f"alone_{i}").run(progress=False)
        assert _rows(tmp_path / f"packed_{i}") == _rows(tmp_path / f"alone_{i}")


def test_cases_of_packed_runs_replay_bit_for_bit(tmp_path):
    """Two crashable zoo followers (docs/zoo.md) attacked by `strong` in one pack: each run finds its
    collision, and each case replays alone, bit for bit (the packed physics is the physics alone)."""
    from mjarl.testing.cases import Case, replay

    configs = [AttackConfig(follower=f, lead_speed_mps=(12.0, 35.0), episodes=32, worlds=8, episode_s=120.0, seed=0,
                            adversary="strong", friction=mu, stop_at_first_collision=True)
               for f, mu in (("reaction_delay", 0.4), ("acc_iso15622", 1.0))]
    pack = AttackPack([(c, tmp_path / f"run_{i}") for i, c in enumerate(configs)])
    assert pack.run(progress=False)
    for i, run in enumerate(pack.runs):
        assert run.collisions >= 1, f"{configs[i].follower}: no collision in {run.finished} episodes"
        case = Case.load(next((tmp_path / f"run_{i}" / "cases").glob("*.json")))
        result = replay(case, trust=True)
        assert result.bit_exact and result.collided
