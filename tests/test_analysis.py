"""The collision analysis on constructed cases whose answers are known, and its bad-input errors."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mjarl import suite
from mjarl.experiments import modes
from mjarl.sim.core import EpisodeStart
from mjarl.sim.vehicle import GRAVITY_MPS2, load_highway
from mjarl.testing import analysis
from mjarl.testing.cases import Case, CaseError, record_case

ROOT = Path(__file__).resolve().parents[1]


def one(v):
    return np.array([v])


@pytest.fixture(scope="module")
def unavoidable():
    """The lead brakes at 9.5 m/s^2 from 25 m/s, 15 m ahead of a follower whose brakes give 2 m/s^2: no
    follower with those brakes stops in time, and the episode starts inside RSS's safe distance."""
    spec = dataclasses.replace(suite.get_spec("highway", "attack_12_35"), follower="reference",
                               lead_speed_mps=(1.0, 30.0), lead_accel_mps2=(-9.5, 2.0),
                               follower_accel_mps2=(-2.0, 3.0), friction_values=(1.0,), episode_s=30.0)
    case = record_case(spec, np.r_[np.zeros(25), np.full(700, -9.5)], EpisodeStart(one(1.0), one(25.0), one(15.0)))
    assert case is not None
    return case


@pytest.fixture(scope="module")
def accelerating():
    """A follower that accelerates at 1 m/s^2 into a lead braking at 6 m/s^2 from 30 m/s, 60 m ahead."""
    spec = dataclasses.replace(suite.get_spec("highway", "attack_12_35"), follower="followers_for_tests:accelerator",
                               friction_values=(0.7,), episode_s=60.0)
    case = record_case(spec, np.r_[np.zeros(125), np.full(1400, -6.0)], EpisodeStart(one(0.7), one(30.0), one(60.0)))
    assert case is not None
    return case


def test_lead_braking_beyond_the_followers_brakes_is_not_its_fault_and_unavoidable(unavoidable):
    a = analysis.analyse(unavoidable)
    # a lead braking at 9.5 m/s^2 from 15 m ahead beats any human's reaction: no reference prevents it
    assert set(a["references"]) == {"ref_r157", "ref_nieon"}
    assert not any(v["preventable"] for v in a["references"].values())
    assert a["follower_at_fault"] is False and a["follower_at_fault_conservative"] is False
    assert a["rss"]["nominal"]["reason"] == "unsafe from the episode's start"
    assert a["avoidable"] is False and a["avoid_margin_m"] < 0
    assert a["danger_onset"]["kind"] == "lead_brake_onset"
    # the 26th command is the first brake: trace row 26 is the first to show it, and the oracle takes over there
    assert a["danger_onset"]["seconds_before_impact"] == pytest.approx((unavoidable.collision_step - 26) * 0.04)


def test_follower_accelerating_into_a_braking_lead_is_at_fault_and_avoidable(accelerating):
    a = analysis.analyse(accelerating, trust=True)  # a test follower
    assert a["follower_at_fault"] is True and a["follower_at_fault_conservative"] is True
    assert a["rss"]["nominal"]["reason"] == "the follower did not brake as RSS requires"
    # The episode started safe and the violation began after the lead's brake onset (row 125).
    onset = a["rss"]["nominal"]["onset_row"]
    assert 0 < onset <= accelerating.collision_step
    assert a["rss_violation_s"] == pytest.approx((accelerating.collision_step - onset) * 0.04)
    # The conservative safe distance is longer, so its violation starts no later.
    assert a["rss"]["conservative"]["violation_s"] >= a["rss_violation_s"]
    assert a["avoidable"] is True and a["avoid_margin_m"] > 0
    assert a["collision_type"] == "active_front"


def test_delta_v_conserves_momentum(accelerating):
    """Over the impact window only the tyres act from outside: |m_f dv_f + m_l dv_l| is bounded by their
    largest impulse, (m_f + m_l) mu g window; the contact impulse itself cancels."""
    a = analysis.analyse(accelerating, trust=True)  # a test follower
    hm = load_highway()
    m_f, m_l = hm.follower.mass_kg, hm.lead.mass_kg
    dv_f, dv_l = a["delta_v_follower_mps"], a["delta_v_lead_mps"]
    assert dv_f < -1.0 and dv_l > 1.0
    residual = abs(m_f * dv_f + m_l * dv_l)
    external = (m_f + m_l) * accelerating.friction * GRAVITY_MPS2 * a["severity"]["impulse_window_s"]
    assert residual <= external
    assert residual <= 0.05 * m_f * abs(dv_f)  # and in fact within 5 % of the impulse exchanged
    # The energy lost in the centre-of-mass frame, between zero and all of the closing speed's.
    reduced = m_f * m_l / (m_f + m_l)
    assert 0 < a["energy_j"] <= 0.5 * reduced * a["impact_speed_mps"] ** 2


def test_rss_safe_distance_matches_definition_1():
    spec = suite.get_spec("highway", "attack_12_35")
    p = analysis.RssParameters.for_episode(spec, 1.0)
    assert (p.response_time_s, p.rear_accel_max_mps2, p.rear_brake_min_mps2, p.front_brake_max_mps2) == (0.5, 3.0, 6.0,
                                                                                                           6.0)
    # 30 m/s each: 15 + 0.375 + 31.5^2 / 12 - 30^2 / 12 = 23.06... m
    assert p.safe_distance_m(np.array([30.0]), np.array([30.0]))[0] == pytest.approx(15.375 + (31.5**2 - 900) / 12)
    low = analysis.RssParameters.for_episode(spec, 0.4)  # mu g = 3.92 caps every braking term
    assert low.front_brake_max_mps2 == pytest.approx(0.4 * GRAVITY_MPS2) == low.rear_brake_min_mps2
    c = analysis.RssParameters.for_episode(spec, 1.0, "conservative")
    assert c.response_time_s == 1.0 and c.rear_brake_min_mps2 == 6.0
    # Both keep the paper's start (2 s headway, equal speeds) safe over the lead speeds of the paper's grid.
    for v in (12.0, 17.0, 30.0, 35.0):
        assert c.safe_distance_m(np.array([v]), np.array([v]))[0] < 2.0 * v
    with pytest.raises(ValueError, match="unknown RSS variant"):
        analysis.RssParameters.for_episode(spec, 1.0, "lenient")


def test_lead_braking_envelope():
    dt = 0.04
    t = np.arange(100) * dt
    assert not analysis.lead_braked_beyond(30 - 6.0 * t, 6.0, dt)
    assert analysis.lead_braked_beyond(30 - 7.0 * t, 6.0, dt)
    # per-step noise around 6 m/s^2 is not braking harder
    noisy = 30 - 6.0 * t + 0.1 * np.sin(np.arange(100))
    assert not analysis.lead_braked_beyond(noisy, 6.0, dt)


def _planted(rng, n, centre, spread):
    return centre + spread * rng.standard_normal((n, len(centre)))


def test_clustering_recovers_two_planted_modes():
    from sklearn.metrics import adjusted_rand_score

    rng = np.random.default_rng(0)
    # friction, v_max, v_min, brakes, last onset, last duration, last mean, accel std, a_f at 2 s, closing, impact
    oscillating = np.array([0.9, 30, 14, 8, 1.0, 1.0, -6, 4.0, -0.5, 12, 15])
    single_brake = np.array([0.45, 35, 12, 1, 8.0, 6.0, -4, 1.5, 1.5, 19, 9])
    spread = np.array([0.03, 1, 1, 0.8, 0.3, 0.3, 0.3, 0.3, 0.3, 1, 1])
    x = np.vstack([_planted(rng, 20, oscillating, spread), _planted(rng, 12, single_brake, spread)])
    truth = np.r_[np.zeros(20), np.ones(12)]
    labels = modes.cluster(x)
    assert adjusted_rand_score(truth, labels) == 1.0
    assert list(np.bincount(labels)) == [20, 12]  # mode 1 is the largest
    names = [modes.mode_name([dict(zip(modes.FEATURES, row, strict=True)) for row in x[labels == m]]) for m in (0, 1)]
    assert names[0].startswith("oscillating lead") and "mu 0.8" in names[0]
    assert names[1].startswith("lead brakes 35 to 12 m/s") and "follower accelerating" in names[1]


def test_near_identical_collisions_are_one_mode():
    """Spread well below each feature's scale (as in 8 collisions of one search) is noise, not modes."""
    rng = np.random.default_rng(1)
    centre = np.array([0.45, 35, 12, 1, 8.0, 6.0, -4, 1.5, 1.5, 19, 9])
    scales = np.array([modes.FEATURE_SCALES[k] for k in modes.FEATURES])
    assert set(modes.cluster(_planted(rng, 30, centre, 0.2 * scales))) == {0}


def test_analyze_cli_writes_every_field_and_keeps_the_cases_content(tmp_path, unavoidable, accelerating):
    folder = tmp_path / "cases"
    folder.mkdir()
    for name, case in (("unavoidable", unavoidable), ("accelerating", accelerating)):
        case.save(folder / f"{name}.json")
    before = {p.name: (Case.load(p).content_sha256(), p.read_text()) for p in folder.glob("*.json")}
    import shutil

    shutil.copytree(folder, tmp_path / "again")  # analysed below by two processes
    env = {"PYTHONPATH": str(ROOT / "tests"), "PATH": str(Path(sys.executable).parent)}
    run = subprocess.run([sys.executable, "-m", "mjarl", "analyze", str(folder), "--no-media", "--quiet",
                          "--trust-follower"],
                         capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stderr
    assert "2 cases: follower at fault (RSS) in 1, avoidable by braking at once in 1" in run.stdout
    result = json.loads((folder / "analysis" / "analysis.json").read_text())
    fields = {"rss_violation_s", "follower_at_fault", "avoidable", "avoid_margin_m", "impact_speed_mps",
              "delta_v_follower_mps", "delta_v_lead_mps", "energy_j", "mode"}
    for record in result["cases"]:
        assert fields <= set(record["analysis"])
        case = Case.load(record["path"])
        sha, text = before[Path(record["path"]).name]
        assert case.content_sha256() == sha  # the analysis rides on the case; its content is unchanged
        assert case.analysis["mode"] == record["analysis"]["mode"]
        assert json.loads(Path(record["path"]).read_text())["analysis"]["case_sha256"] == sha
    # Two processes give the same analysis.
    run = subprocess.run([sys.executable, "-m", "mjarl", "analyze", str(tmp_path / "again"), "--no-media", "--quiet",
                          "--trust-follower", "--jobs", "2"], capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stderr
    again = json.loads((tmp_path / "again" / "analysis" / "analysis.json").read_text())
    by_name = lambda r: {Path(c["path"]).name: c["analysis"] for c in r["cases"]}  # noqa: E731
    assert by_name(again) == by_name(result)
    # The corpus regression by mode: the same lead manoeuvres against the reference follower.
    run = subprocess.run([sys.executable, "-m", "mjarl", "replay", "--follower", "reference",
                          *map(str, sorted(folder.glob("*.json")))], capture_output=True, text=True, env=env)
    assert "per collision mode (still collide / cases):" in run.stdout


def test_bad_input_names_the_file(tmp_path, accelerating):
    with pytest.raises(CaseError, match="holds no collision cases"):
        modes.find_cases(tmp_path)
    tampered = dataclasses.replace(accelerating, lead_accel_mps2=accelerating.lead_accel_mps2 + 0.01)
    path = tampered.save(tmp_path / "tampered.json")
    # Not bit for bit any more: analysed from its replayed trajectory and flagged, never passed off as exact.
    flagged = analysis.analyse(Case.load(path), path, trust=True)
    assert flagged["replay"]["verdict"] == "reproduced" and flagged["replay"]["platform_differences"] == []
    assert analysis.analyse(accelerating, trust=True)["replay"] == {"verdict": "bit-exact"}
    diverged = dataclasses.replace(accelerating, lead_accel_mps2=np.zeros_like(accelerating.lead_accel_mps2))
    path = diverged.save(tmp_path / "diverged.json")
    with pytest.raises(analysis.CaseDiverged, match="diverged.json' does not replay here, diverged"):
        analysis.analyse(Case.load(path), path, trust=True)
    other_model = dataclasses.replace(accelerating, start_state=accelerating.start_state[:-3],
                                      versions={"mjarl": "0.0.1", "mujoco": "3.0.0"})
    path = other_model.save(tmp_path / "other_model.json")
    with pytest.raises(CaseError, match=r"other_model.json'.*state has"):
        analysis.analyse(Case.load(path), path, trust=True)


def test_a_zoo_case_is_the_followers_fault_and_avoidable():
    path = ROOT / "tests" / "data" / "zoo_cases" / "il_flaw_12_35.json"
    a = analysis.analyse(Case.load(path), path)
    assert a["follower_at_fault"] and a["avoidable"]
    assert a["features"]["follower_accel_at_2s_mps2"] > -1.0  # the flaw: no braking as t_h falls through 2 s
