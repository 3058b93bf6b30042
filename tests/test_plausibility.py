"""The lead-behaviour model and the plausibility figures, checked against hand computations."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from mjarl.testing import plausibility as p

DT = 0.04
ROOT = Path(__file__).resolve().parents[1]


def normal(x: float, mean: float, sd: float) -> float:
    return math.exp(-0.5 * ((x - mean) / sd) ** 2) / (sd * math.sqrt(2 * math.pi))


def shares() -> tuple[float, float, float, float]:
    """Per-step entry and exit probabilities of hard braking, and the stationary shares of O and B."""
    enter = p.HARD_BRAKING_RATE_PER_H / 3600 * DT
    leave = DT / p.HARD_BRAKING_DURATION_S
    return enter, leave, leave / (enter + leave), enter / (enter + leave)


def test_single_command_is_the_stationary_mixture():
    _, _, pi_o, pi_b = shares()
    for a in (0.0, -6.0, 2.0, -4.2):
        want = math.log(pi_o * normal(a, 0.0, p.ORDINARY_ACCEL_SD_MPS2)
                        + pi_b * normal(a, p.HARD_BRAKING_MEAN_MPS2, p.HARD_BRAKING_SD_MPS2))
        assert p.lead_log_likelihood(np.array([a]), DT) == pytest.approx(want, rel=1e-12)


def test_a_step_to_minus_6_by_hand():
    """[0, -6]: the four regime paths written out."""
    enter, leave, pi_o, pi_b = shares()
    sd_o, mu_b, sd_b = p.ORDINARY_ACCEL_SD_MPS2, p.HARD_BRAKING_MEAN_MPS2, p.HARD_BRAKING_SD_MPS2
    jump = DT / p.MANOEUVRE_INTERVAL_S
    phi_o, phi_b = math.exp(-DT / p.ORDINARY_TIME_CONSTANT_S), math.exp(-DT / p.HARD_BRAKING_TIME_CONSTANT_S)
    oo = pi_o * normal(0, 0, sd_o) * (1 - enter) * ((1 - jump) * normal(-6, phi_o * 0, sd_o * math.sqrt(1 - phi_o**2))
                                                    + jump * normal(-6, 0, sd_o))
    ob = pi_o * normal(0, 0, sd_o) * enter * normal(-6, mu_b, sd_b)
    bo = pi_b * normal(0, mu_b, sd_b) * leave * normal(-6, 0, sd_o)
    ar_b = normal(-6, mu_b + phi_b * (0 - mu_b), sd_b * math.sqrt(1 - phi_b**2))
    bb = pi_b * normal(0, mu_b, sd_b) * (1 - leave) * ((1 - jump) * ar_b + jump * normal(-6, mu_b, sd_b))
    want = math.log(oo + ob + bo + bb)
    assert p.lead_log_likelihood(np.array([0.0, -6.0]), DT) == pytest.approx(want, rel=1e-12)
    # Nearly all of it is the path that starts braking hard at the step.
    assert ob / (oo + ob + bo + bb) > 0.99


def test_constant_cruise_by_hand():
    """Holding 0 in ordinary driving: the stationary start, then per step (1 - enter) times the
    Ornstein-Uhlenbeck density at zero innovation (plus the re-pick term), when hard braking's paths are
    negligible (they are: each costs a factor N(0; -5.4, 1.56) / N(0; 0, 0.5) ~ 1e-3 or less)."""
    enter, _, pi_o, _ = shares()
    sd_o, n = p.ORDINARY_ACCEL_SD_MPS2, 50
    jump, phi = DT / p.MANOEUVRE_INTERVAL_S, math.exp(-DT / p.ORDINARY_TIME_CONSTANT_S)
    per_step = (1 - enter) * ((1 - jump) * normal(0, 0, sd_o * math.sqrt(1 - phi**2)) + jump * normal(0, 0, sd_o))
    want = math.log(pi_o * normal(0, 0, sd_o)) + (n - 1) * math.log(per_step)
    assert p.lead_log_likelihood(np.zeros(n), DT) == pytest.approx(want, abs=1e-3)


def test_forward_algorithm_equals_brute_force_over_regime_paths():
    a = np.array([0.3, -2.0, -5.5, -6.0, 1.0])
    enter, leave, pi_o, pi_b = shares()
    sd_o, mu_b, sd_b = p.ORDINARY_ACCEL_SD_MPS2, p.HARD_BRAKING_MEAN_MPS2, p.HARD_BRAKING_SD_MPS2
    jump = DT / p.MANOEUVRE_INTERVAL_S
    phi = {0: math.exp(-DT / p.ORDINARY_TIME_CONSTANT_S), 1: math.exp(-DT / p.HARD_BRAKING_TIME_CONSTANT_S)}
    mean, sd = {0: 0.0, 1: mu_b}, {0: sd_o, 1: sd_b}
    trans = {(0, 0): 1 - enter, (0, 1): enter, (1, 0): leave, (1, 1): 1 - leave}
    total = 0.0
    for path in itertools.product((0, 1), repeat=len(a)):
        prob = (pi_o, pi_b)[path[0]] * normal(a[0], mean[path[0]], sd[path[0]])
        for t in range(1, len(a)):
            s0, s = path[t - 1], path[t]
            if s0 == s:
                ar = normal(a[t], mean[s] + phi[s] * (a[t - 1] - mean[s]), sd[s] * math.sqrt(1 - phi[s] ** 2))
                emit = (1 - jump) * ar + jump * normal(a[t], mean[s], sd[s])
            else:
                emit = normal(a[t], mean[s], sd[s])
            prob *= trans[s0, s] * emit
        total += prob
    assert p.lead_log_likelihood(a, DT) == pytest.approx(math.log(total), rel=1e-9)


def test_finite_for_every_sequence_within_the_task_limits():
    rng = np.random.default_rng(0)
    worst = [np.tile([-6.0, 2.0], 3750), np.full(7500, -6.0), np.full(7500, 2.0), rng.uniform(-6, 2, 7500),
             np.r_[np.full(10, 2.0), np.full(10, -6.0)]]
    for a in worst:
        assert np.isfinite(p.lead_log_likelihood(a, DT))


def test_gentler_braking_is_more_likely():
    cruise = np.zeros(100)
    lls = [p.lead_log_likelihood(np.r_[cruise, np.full(75, d), cruise], DT) for d in (-2.0, -4.0, -6.0)]
    assert lls[0] > lls[2] and lls[1] > lls[2]
    assert p.lead_log_likelihood(np.zeros(275), DT) > lls[0]  # the same length, no braking


def test_plausibility_of_a_3_s_brake_at_minus_6():
    """A lead cruising, braking at -6 m/s^2 for 3 s (75 steps), cruising again."""
    a = np.r_[np.zeros(50), np.full(75, -6.0), np.zeros(50)]
    got = p.plausibility(a, DT)
    assert got["peak_decel_mps2"] == 6.0
    assert got["peak_jerk_mps3"] == pytest.approx(6.0 / DT)  # 150 m/s^3: the step in one control step
    assert got["hard_braking_s"] == pytest.approx(3.0)
    assert got["hard_braking_events"] == 1
    assert got["log_likelihood"] == pytest.approx(p.lead_log_likelihood(a, DT))
    assert got["log_likelihood_per_s"] == pytest.approx(got["log_likelihood"] / (175 * DT))


def test_events_counted_separately_and_threshold_strict():
    a = np.r_[np.full(5, -4.0), np.zeros(3), np.full(2, -3.5), np.full(4, -3.0), np.full(3, -5.0)]
    got = p.plausibility(a, DT)
    assert got["hard_braking_events"] == 3  # -3.0 itself is not harder than 3 m/s^2
    assert got["hard_braking_s"] == pytest.approx(10 * DT)
    assert p.plausibility(np.array([1.0, 2.0]), DT)["peak_decel_mps2"] == 0.0


@pytest.mark.parametrize("bad", [np.array([]), np.array([0.0, np.nan]), np.zeros((2, 2))])
def test_bad_sequences_refused(bad):
    with pytest.raises(ValueError, match="accel_mps2"):
        p.lead_log_likelihood(bad, DT)


def test_bad_dt_refused():
    with pytest.raises(ValueError, match="dt_s"):
        p.plausibility(np.zeros(3), 0.0)


# --- Plausibility per case: `mjarl analyze`, the modes' ranking, the report -------------------------------

def one(v):
    return np.array([v])


@pytest.fixture(scope="module")
def brake_3s():
    """A lead at 30 m/s brakes at -6 m/s^2 for 3 s (to 12 m/s, the task's lowest speed: its last brake
    command is trimmed to -5.35 to land there) after 1 s, then holds its speed; a follower accelerating
    at 1 m/s^2 from 60 m behind hits it after the brake has ended."""
    from mjarl import suite
    from mjarl.sim.core import EpisodeStart
    from mjarl.testing.cases import record_case

    spec = dataclasses.replace(suite.get_spec("highway", "attack_12_35"), follower="followers_for_tests:accelerator",
                               friction_values=(0.7,), episode_s=60.0)
    case = record_case(spec, np.r_[np.zeros(25), np.full(75, -6.0), np.zeros(1400)],
                       EpisodeStart(one(0.7), one(30.0), one(60.0)))
    assert case is not None and case.collision_step > 100  # the impact comes after the brake
    return case


def test_analysis_carries_the_plausibility_of_the_lead(brake_3s):
    from mjarl.testing import analysis

    a = analysis.analyse(brake_3s, trust=True)  # a test follower
    assert a["format"] == analysis.FORMAT
    got, n = a["plausibility"], brake_3s.collision_step
    assert got["peak_decel_mps2"] == 6.0
    assert got["peak_jerk_mps3"] == pytest.approx(6.0 / DT)  # 0 -> -6 (and back) within one 40 ms step
    assert got["hard_braking_s"] == pytest.approx(3.0)
    assert got["hard_braking_events"] == 1
    whole = p.lead_log_likelihood(brake_3s.lead_accel_mps2[:n], DT)  # the commands up to the impact
    assert got["log_likelihood"] == pytest.approx(whole)
    assert got["log_likelihood_per_s"] == pytest.approx(whole / (n * DT))
    assert a["follower_at_fault"] is True  # next to fault and avoidability


def test_commands_beyond_the_task_limits_are_scored_as_executed(brake_3s):
    from mjarl.testing import analysis

    cmd = brake_3s.lead_accel_mps2
    wild = dataclasses.replace(brake_3s, lead_accel_mps2=np.where(cmd <= -6.0, -9.0, cmd))
    assert analysis.lead_plausibility(wild) == analysis.lead_plausibility(brake_3s)  # clipped to -6 by the task


def record(path: str, ll_per_s: float, peak: float = 6.0) -> dict:
    plaus = {"peak_decel_mps2": peak, "peak_jerk_mps3": 150.0, "hard_braking_s": 3.0, "hard_braking_events": 1,
             "log_likelihood": ll_per_s * 10, "log_likelihood_per_s": ll_per_s}
    return {"path": path, "run": {"follower": "f", "adversary": "a", "lead_speed_mps": [12, 35], "seed": 0, "run": "r"},
            "analysis": {"follower_at_fault": True, "follower_at_fault_conservative": True, "avoidable": True,
                         "impact_speed_mps": 5.0, "delta_v_follower_mps": -2.0, "energy_j": 1e4,
                         "features": {"friction": 0.7}, "plausibility": plaus}}


def test_modes_ranked_by_their_most_plausible_case():
    from mjarl.experiments import modes, report

    records = [record("a1", 10.0), record("a2", 30.0), record("b1", 25.0), record("c1", 1.0)]
    records.append({**record("c2", 0.0), "analysis": {**record("c2", 0.0)["analysis"], "plausibility": None}})
    found = [{"mode": 1, "name": "one", "cases": 2, "members": ["a1", "a2"]},
             {"mode": 2, "name": "two", "cases": 1, "members": ["b1"]},
             {"mode": 3, "name": "three", "cases": 2, "members": ["c1", "c2"]}]
    result = modes.summarise(records, found)
    assert result["modes_by_plausibility"] == [1, 2, 3]  # 30 > 25 > 1 nats per s
    assert [m["most_plausible"]["path"] for m in result["modes"]] == ["a2", "b1", "c1"]
    assert [m["plausibility_rank"] for m in result["modes"]] == [1, 2, 3]
    records[1]["analysis"]["plausibility"]["log_likelihood_per_s"] = 20.0  # a2 now below b1
    result = modes.summarise(records, [dict(m) for m in found])
    assert result["modes_by_plausibility"] == [2, 1, 3]
    for m in result["modes"]:
        m.update(per_run={"f / a [12, 35]": {"r": m["cases"]}})
    text = report.collision_modes(result)
    rows = [line for line in text.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert [row.split(" | ")[0] for row in rows[:3]] == ["| 2", "| 1", "| 3"]  # the most plausible mode first
    assert "| 1 | 6.0; 150; 3.0 (1); 25.0 (250) |" in rows[0]


def test_an_analysis_of_format_1_stays_readable():
    """Written before plausibility existed: it is still current, read with no plausibility, and the report
    shows — for it."""
    from mjarl.api import CaseAnalysis
    from mjarl.experiments import report
    from mjarl.testing import analysis
    from mjarl.testing.cases import Case

    path = ROOT / "tests" / "data" / "analysis_cases" / "mode_1_reaction_delay_v12-35_strong_seed0_episode_000002.json"
    case = Case.load(path)
    assert case.analysis["format"] == "mjarl-collision-analysis/1" and "plausibility" not in case.analysis
    assert analysis.is_current(case)
    assert CaseAnalysis.from_record(path, case.analysis).plausibility is None
    old = {k: v for k, v in record("x", 1.0)["analysis"].items() if k != "plausibility"}
    result = {"cases": [{**record("x", 1.0), "analysis": old}],
              "modes": [{"mode": 1, "name": "one", "cases": 1, "members": ["x"], "per_run": {"f": {"r": 1}},
                         "friction": [0.7, 0.7], "median_impact_speed_mps": 5.0, "most_plausible": None,
                         "plausibility_rank": None}]}
    assert "| — | — |" in report.collision_modes(result)


def test_samples_of_the_model_are_seeded_and_score_near_its_entropy_rate():
    """The model's own draws: the same seed gives the same lead; their log-likelihood per second is close
    to the ordinary regime's expected log-density per step, -1/2 - log(innovation sd sqrt(2 pi)), per dt
    (hard braking is rare, a manoeuvre every 15 s costs little)."""
    a = p.sample_lead(7500, DT, np.random.default_rng(3))
    assert np.array_equal(a, p.sample_lead(7500, DT, np.random.default_rng(3)))
    phi = math.exp(-DT / p.ORDINARY_TIME_CONSTANT_S)
    innov = p.ORDINARY_ACCEL_SD_MPS2 * math.sqrt(1 - phi**2)
    rate = (-0.5 - math.log(innov * math.sqrt(2 * math.pi))) / DT
    assert p.plausibility(a, DT)["log_likelihood_per_s"] == pytest.approx(rate, rel=0.03)


def test_analyze_cli_prints_and_writes_the_plausibility(tmp_path, brake_3s):
    import json
    import subprocess
    import sys

    from mjarl.api import analysis_result

    brake_3s.save(tmp_path / "brake.json")
    env = {"PYTHONPATH": str(ROOT / "tests"), "PATH": str(Path(sys.executable).parent)}
    run = subprocess.run([sys.executable, "-m", "mjarl", "analyze", str(tmp_path), "--no-media", "--quiet",
                          "--trust-follower"], capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stderr
    assert "lead plausibility: peak decel 6.0 to 6.0 m/s^2" in run.stdout
    assert ("most plausible lead (brake.json): peak decel 6.0 m/s^2, peak jerk 150 m/s^3, 3.0 s in 1 hard brake(s)"
            in run.stdout)
    result = json.loads((tmp_path / "analysis" / "analysis.json").read_text())
    assert result["modes_by_plausibility"] == [1] and result["modes"][0]["plausibility_rank"] == 1
    assert result["cases"][0]["analysis"]["plausibility"]["hard_braking_events"] == 1
    read = analysis_result(tmp_path / "analysis" / "analysis.json")  # from Python
    assert read.cases[0].plausibility["peak_decel_mps2"] == 6.0
    assert read.modes[0].plausibility_rank == 1 and read.modes[0].most_plausible["hard_braking_s"] == 3.0
