"""The follower zoo (issue 10): every follower behaves as its definition says, in closed loop on the
physics where the definition is about physics; none reads the road friction; a world's commands do not
depend on how many worlds run; stateful followers resume exactly from their state_dict; and every
committed zoo crash case replays bit for bit."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from mjarl.agents import followers, zoo
from mjarl.agents.controllers import ReferenceFollower
from mjarl.episodes.arena import Arena
from mjarl.errors import ConfigError, MjarlError
from mjarl.learn.train_il import ILConfig
from mjarl.nn import weights
from mjarl.sim import tasks
from mjarl.sim.core import EpisodeStart, Observation, headway
from mjarl.testing.cases import Case, replay

ROOT = Path(__file__).resolve().parents[1]
# The ground truth's cases (locking_5ms, benchmarks/zoo_ground_truth.py) and those `strong` found at the default
# physics (abs_40ms, docs/zoo.md).
CASES = sorted((ROOT / "tests" / "data" / "zoo_cases").glob("*.json")) + sorted(
    (ROOT / "tests" / "data" / "zoo_cases_abs_40ms").glob("*.json")
)
STATEFUL = ["acc_iso15622", "reaction_delay", "friction_blind_aeb"]


def make_obs(v_f, v_rel, gap, a_lead=0.0, a_f=0.0, friction=0.7) -> Observation:
    """An observation for len(v_f) worlds from the follower speed, relative speed and gap (SI units)."""
    v_f = np.atleast_1d(np.asarray(v_f, dtype=np.float64))
    n = len(v_f)

    def full(x):
        return np.broadcast_to(np.asarray(x, dtype=np.float64), (n,)).copy()

    v_rel, gap = full(v_rel), full(gap)
    return Observation(
        follower_speed_mps=v_f,
        follower_accel_mps2=full(a_f),
        relative_speed_mps=v_rel,
        gap_m=gap,
        headway_s=headway(gap, v_f),
        lead_speed_mps=v_f + v_rel,
        lead_accel_mps2=full(a_lead),
        friction=full(friction),
        collision=np.zeros(n, bool),
    )


def fresh(name: str, worlds: int = 1):
    """An unguarded zoo follower, reset for `worlds` worlds."""
    follower = zoo.ZOO[name]()
    follower.reset(np.arange(worlds), [np.random.default_rng(i) for i in range(worlds)])
    return follower


def lead_arena(follower: str, friction: float, speed_mps: float, gap_m: float, worlds: int = 1, **spec_kwargs):
    """An adversarial-task arena whose worlds all start at the given friction, speed and gap."""
    spec = tasks.get_spec("highway", "attack_12_35", follower=follower, **spec_kwargs)
    arena = Arena(spec, worlds, seed=0)
    arena.reset()
    start = EpisodeStart(
        friction=np.full(worlds, friction), speed_mps=np.full(worlds, speed_mps), gap_m=np.full(worlds, gap_m)
    )
    arena.obs = arena.worlds.reset(np.arange(worlds), start)
    return arena


def test_the_zoo_has_six_loadable_documented_followers():
    assert len(zoo.ZOO) >= 6
    assert [name for name, _ in zoo.describe()] == list(zoo.ZOO)
    for name, line in zoo.describe():
        follower = followers.load(name)
        assert isinstance(follower, followers.GuardedFollower)
        assert follower.name.startswith(name) and line and "\n" not in line
        doc = zoo.ZOO[name].__doc__ or ""
        assert "Weakness" in doc or "weakness" in doc, f"{name}'s docstring states no weakness"
    with pytest.raises(followers.FollowerError, match="acc_iso15622"):
        followers.load("acc_iso_15622")


@pytest.mark.parametrize("name", list(zoo.ZOO))
def test_no_zoo_follower_reads_the_road_friction(name):
    rng = np.random.default_rng(1)
    dry, icy = fresh(name, 8), fresh(name, 8)
    for _ in range(60):
        v_f = rng.uniform(12, 35, 8)
        kwargs = dict(
            v_f=v_f,
            v_rel=rng.uniform(-10, 5, 8),
            gap=rng.uniform(3, 120, 8),
            a_lead=rng.uniform(-6, 2, 8),
            a_f=rng.uniform(-3, 2, 8),
        )
        np.testing.assert_array_equal(
            dry.act(make_obs(**kwargs, friction=1.0)), icy.act(make_obs(**kwargs, friction=0.4))
        )


@pytest.mark.parametrize("name", list(zoo.ZOO))
def test_a_worlds_commands_do_not_depend_on_how_many_worlds_run(name):
    commands = np.random.default_rng(2).uniform(-6, 2, (150, 16))
    gaps = []
    for worlds in (1, 16):
        spec = tasks.get_spec("highway", "attack_12_35", follower=name, episode_s=10.0)
        arena = Arena(spec, worlds, seed=3)
        arena.reset()
        trace = []
        for k in range(150):
            step = arena.step(commands[k, :worlds])
            trace.append((step.obs.gap_m[0], step.follower_cmd_mps2[0]))
        gaps.append(np.array(trace))
    np.testing.assert_array_equal(gaps[0], gaps[1])


@pytest.mark.parametrize("name", STATEFUL)
def test_state_dict_round_trip_resumes_exactly(name):
    rng = np.random.default_rng(4)
    sequence = [
        dict(
            v_f=rng.uniform(12, 35, 5),
            v_rel=rng.uniform(-8, 4, 5),
            gap=rng.uniform(5, 90, 5),
            a_lead=rng.uniform(-6, 2, 5),
        )
        for _ in range(80)
    ]
    original = fresh(name, 3)  # state for 3 worlds that grows to 5 on a later reset
    original.reset(np.array([4]), [np.random.default_rng(9)])
    for kwargs in sequence[:50]:
        original.act(make_obs(**kwargs))
    state = original.state_dict()
    assert all(isinstance(v, np.ndarray) for v in state.values())
    restored = zoo.ZOO[name]()
    # the attack run's checkpoint path: numpy -> torch tensors -> numpy
    restored.load_state_dict({k: torch.from_numpy(v).numpy() for k, v in state.items()})
    for kwargs in sequence[50:]:
        np.testing.assert_array_equal(original.act(make_obs(**kwargs)), restored.act(make_obs(**kwargs)))


@pytest.mark.parametrize("name", STATEFUL)
def test_acting_in_worlds_never_reset_is_a_clear_error(name):
    follower = fresh(name, 2)
    with pytest.raises(zoo.ZooFollowerError, match="reset for only 2"):
        follower.act(make_obs(v_f=np.full(3, 25.0), v_rel=0.0, gap=50.0))


def test_bad_zoo_configs_are_refused_naming_the_value():
    with pytest.raises(ConfigError, match="1.61"):
        zoo.ReactionDelayFollower(delay_s=1.61)
    with pytest.raises(ConfigError, match="time_headway_s.*-1"):
        zoo.IDMFollower(time_headway_s=-1.0)
    with pytest.raises(ConfigError, match="high_speed_mps"):
        zoo.ISO15622ACC(low_speed_mps=25.0)
    assert issubclass(ConfigError, MjarlError)


# --- each follower against its definition ------------------------------------------------------------


def test_il_flaw_accelerates_beyond_2s_headway_while_the_lead_brakes_and_closes_fast():
    flaw, reference = fresh("il_flaw", 3), ReferenceFollower()
    # t_h = 3 s at 25 m/s, the lead 10 m/s slower and braking at 6 m/s^2
    obs = make_obs(v_f=np.full(3, 25.0), v_rel=[-10.0, -5.0, 0.0], gap=75.0, a_lead=-6.0)
    accel = flaw.act(obs)
    assert np.all(accel > 0.5), accel  # the flaw: it keeps accelerating towards t_h = 2 s
    assert np.all(np.diff(accel) == 0), "above 2 s the closing speed plays no part"
    assert reference.act(obs)[0] < -2.0, "a sound headway law brakes in the same situation"
    below = flaw.act(make_obs(v_f=[25.0], v_rel=-10.0, gap=45.0))  # t_h = 1.8 s: it does brake
    assert below[0] < -5.0


def test_acc_respects_the_iso15622_envelope_in_closed_loop():
    acc = zoo.ISO15622ACC()
    decel, accel, jerk = acc._limits(np.array([0.0, 5.0, 12.5, 20.0, 35.0]))
    np.testing.assert_allclose(decel, [5.0, 5.0, 4.25, 3.5, 3.5])
    np.testing.assert_allclose(accel, [4.0, 4.0, 3.0, 2.0, 2.0])
    np.testing.assert_allclose(jerk, [5.0, 5.0, 3.75, 2.5, 2.5])
    # highway speed, dry road: the lead pulls away, then brakes at 6 m/s^2 and the ACC cannot follow
    arena = lead_arena("acc_iso15622", friction=1.0, speed_mps=30.0, gap_m=60.0, episode_s=60.0)
    inner = arena.driver.inner
    commands, speeds = [], []
    lead = np.r_[np.full(150, 2.0), np.full(50, 0.0), np.full(300, -6.0)]
    for a in lead:
        speeds.append(arena.obs.follower_speed_mps[0])
        arena.step(np.array([a]))
        commands.append(inner._command[0])
    commands, speeds = np.array(commands), np.array(speeds)
    high = speeds >= 20.0
    max_decel, _, _ = acc._limits(speeds)
    assert np.all(commands >= -max_decel - 1e-12), "never more than the speed's automatic deceleration limit"
    assert commands[high].min() == pytest.approx(-3.5), "3.5 m/s^2 at highway speed, and it needs all of it"
    assert commands.min() < -3.5, "below 20 m/s the standard allows more"
    assert commands.max() <= 2.0 + 1e-12 and commands.max() > 1.0
    steps = np.abs(np.diff(np.r_[0.0, commands]))
    assert steps[high].max() <= 2.5 * 0.04 + 1e-12
    assert steps[high].max() == pytest.approx(2.5 * 0.04), "the jerk limit is what shapes its braking"


def test_reaction_delay_step_response_lags_by_its_delay():
    follower = fresh("reaction_delay")
    law = ReferenceFollower()
    steady = dict(v_f=[25.0], v_rel=0.0, gap=50.0)  # on target: the law asks for 0
    alarm = dict(v_f=[25.0], v_rel=-6.0, gap=40.0)  # closing fast, too close
    out = [follower.act(make_obs(**steady))[0] for _ in range(10)]
    out += [follower.act(make_obs(**alarm))[0] for _ in range(60)]
    delay = follower.delay_steps
    assert delay == 40
    wanted = law.act(make_obs(**alarm))[0]
    assert wanted < -3.0
    assert out[: 10 + delay] == [0.0] * (10 + delay), "nothing happens for 1.6 s"
    assert out[10 + delay :] == [wanted] * (60 - delay)
    # a world that has just started has seen only its start: its first command, not zeros
    follower.reset(np.array([0]), [np.random.default_rng(0)])
    assert follower.act(make_obs(**alarm))[0] == wanted


def test_idm_settles_at_its_closed_form_equilibrium_gap():
    idm = zoo.IDMFollower()
    assert idm.desired_speed_mps == pytest.approx(33.333, abs=1e-3) and idm.time_headway_s == 1.6
    arena = lead_arena("idm", friction=0.7, speed_mps=25.0, gap_m=90.0, episode_s=200.0)
    for _ in range(int(180 / 0.04)):
        step = arena.step(np.zeros(1))
    obs = step.obs
    assert abs(obs.relative_speed_mps[0]) < 0.01
    v = obs.follower_speed_mps[0]
    s_e = (2.0 + v * 1.6) / np.sqrt(1.0 - (v / (120 / 3.6)) ** 4)
    assert idm.equilibrium_gap_m(v) == pytest.approx(s_e)
    assert obs.gap_m[0] == pytest.approx(s_e, abs=0.3), (obs.gap_m[0], s_e)  # 50.8 m at 25 m/s, not 2 s x v
    assert abs(obs.gap_m[0] - 2.0 * v) > 0.5


def _aeb_first_full_brake(friction: float) -> tuple[int | None, bool]:
    """Step at which friction_blind_aeb first asks for full braking behind a lead braking at 6 m/s^2."""
    # 1 s headway at 30 m/s; the lead brakes to the range's 12 m/s and holds it
    arena = lead_arena("friction_blind_aeb", friction=friction, speed_mps=30.0, gap_m=30.0, episode_s=30.0)
    first, collided = None, False
    for k in range(700):
        step = arena.step(np.array([-6.0]))
        if first is None and arena.driver.inner._braking[0]:
            first = k
        if step.obs.collision[0]:
            collided = True
            break
    return first, collided


def test_friction_blind_aeb_brakes_at_the_same_moment_whatever_the_friction():
    # at mu 1.0 and 0.7 the lead achieves the same 6 m/s^2, so the follower sees the same world until its
    # brake fires; the AEB's plan does not know the road, so it fires at the same step
    dry, dry_hit = _aeb_first_full_brake(1.0)
    grippy, grippy_hit = _aeb_first_full_brake(0.7)
    assert dry is not None and dry == grippy, (dry, grippy)
    assert not dry_hit and not grippy_hit
    aeb = zoo.FrictionBlindAEB()
    assert aeb.planned_decel_mps2 == pytest.approx(0.8 * 9.81)
    # the trigger: when the dry-road plan needs all of 0.8 g (a_req = 6 + 10^2 / (2 (gap - 2))), on any road
    trigger_gap_m = 2.0 + 100.0 / (2.0 * (aeb.planned_decel_mps2 - 6.0))
    obs = make_obs(
        v_f=[25.0, 25.0], v_rel=-10.0, gap=[trigger_gap_m * 0.999, trigger_gap_m * 1.001], a_lead=-6.0, friction=0.4
    )
    aeb.reset(np.arange(2), [None, None])
    accel = aeb.act(obs)
    assert accel[0] == -9.0 and accel[1] >= -2.5, accel


def test_il_naturalistic_weights_give_their_training_time_outputs():
    follower = followers.load("il_naturalistic").inner
    card = follower.card
    assert card["config"]["lead_emergency_probability"] == 0
    assert card["sha256"] == weights.sha256(zoo.IL_NATURALISTIC_WEIGHTS)
    with torch.no_grad():
        out = follower.net(torch.tensor(card["probe"]["inputs"])).tolist()
    np.testing.assert_allclose(out, card["probe"]["outputs"], rtol=0, atol=1e-6)
    assert follower.name.startswith("il_naturalistic@")


def test_the_naturalistic_recipe_field_leaves_the_default_recipe_alone():
    default = ILConfig()
    assert "lead_emergency_probability" not in default.card(), "old run folders and the shipped card still match"
    assert dataclasses.asdict(default)["lead_emergency_probability"] == 0.1  # ScriptedLead's default
    assert ILConfig(lead_emergency_probability=0.0).card()["lead_emergency_probability"] == 0.0
    with pytest.raises(ConfigError, match="0.9"):
        ILConfig(lead_emergency_probability=0.9)


# --- the ground truth ----------------------------------------------------------------------------------


def test_there_are_committed_zoo_cases():
    assert CASES, "tests/data/zoo_cases/ holds the zoo's crash cases"
    for path in CASES:
        follower = path.stem.rsplit("_", 2)[0]
        assert follower in zoo.ZOO, path.name


@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_every_committed_zoo_case_replays_bit_for_bit(path):
    case = Case.load(path)
    assert case.spec.follower in zoo.ZOO
    lo, hi = case.spec.lead_speed_mps
    assert path.stem.endswith(f"_{lo:g}_{hi:g}")
    result = replay(case)
    assert result.collided and result.bit_exact, result.summary()
