"""`mjarl minimize` against a follower whose mildest crashing lead is known in closed form, and its errors.

Ground truth: both cars at v0, the bumper gap g0; the lead brakes at a constant b_l to a standstill (its
speed range reaches 0). The follower (`followers_for_tests.DelayedBraker`) holds its speed for a pure
reaction delay tau after the lead's brake onset, then brakes at a fixed b_f < b_l to a standstill. Its
speed is never below the lead's until both stand, so the gap shrinks monotonically, by the difference of
the two stopping distances:
    D(b_l) = v0 tau + v0^2 / (2 b_f) - v0^2 / (2 b_l),
and the cars touch iff D(b_l) >= g0, i.e. b_l >= b* = v0^2 / (2 (v0 tau + v0^2 / (2 b_f) - g0)) (which must
exceed b_f for the premise). The physics tracks a constant command to 0.2 % with no lag (measured here:
-3.00x m/s^2 achieved for -3 asked at 20 m/s, stopping distances within 0.2 % of v^2 / 2b), so the closed
form needs no tracking term; a lag common to both cars would cancel anyway (both shed the same speed).
"""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mjarl import suite
from mjarl.sim.core import EpisodeStart
from mjarl.testing import analysis, minimize
from mjarl.testing.cases import Case, record_case, replay

ROOT = Path(__file__).resolve().parents[1]


def one(v):
    return np.array([v])


def threshold_mps2(v0, g0, tau, b_f):
    """b*, the smallest constant lead deceleration that closes the gap (module docstring)."""
    return v0**2 / (2 * (v0 * tau + v0**2 / (2 * b_f) - g0))


def origin_case(v0, g0, tau, b_f):
    """The lead brakes at the task's limit, 6 m/s^2, from the first step, on a dry road."""
    spec = dataclasses.replace(suite.get_spec("highway", "attack_12_35"),
                               follower=f"followers_for_tests:delayed_braker?delay_s={tau}&brake_mps2={b_f}",
                               lead_speed_mps=(0.0, 35.0), friction_values=(1.0,), episode_s=20.0)
    case = record_case(spec, np.full(spec.episode_steps, -6.0), EpisodeStart(one(1.0), one(v0), one(g0)))
    assert case is not None
    return case


@pytest.mark.parametrize("v0, g0, tau, b_f", [(20.0, 40.0, 1.5, 3.0), (25.0, 50.0, 1.0, 2.5)])
def test_peak_decel_lands_within_5_percent_of_the_closed_form(v0, g0, tau, b_f):
    b_star = threshold_mps2(v0, g0, tau, b_f)
    assert b_f < b_star < 6.0
    case = origin_case(v0, g0, tau, b_f)
    result = minimize.minimize(case, "peak-decel", budget=30, trust=True)
    assert result.case is not None and result.after is not None
    found = result.after["peak_decel_mps2"]
    assert found == pytest.approx(b_star, rel=0.05)
    assert found >= b_star * 0.98  # no crash below the threshold (the physics' small margins aside)
    assert result.before["peak_decel_mps2"] == pytest.approx(6.0)
    # within the task's limits, and the follower at fault in a case that replays bit for bit
    a_lo, a_hi = case.spec.lead_accel_mps2
    assert a_lo <= result.case.lead_accel_mps2.min() and result.case.lead_accel_mps2.max() <= a_hi
    assert replay(result.case, trust=True).verdict == "bit-exact"
    assert analysis.analyse(result.case, trust=True)["follower_at_fault"] is True


def test_a_minimized_case_names_its_origin_outside_its_content(tmp_path):
    case = origin_case(20.0, 40.0, 1.5, 3.0)
    result = minimize.minimize(case, "jerk", budget=12, trust=True, origin_path="origin.json")
    assert result.case is not None and result.after is not None
    assert result.after["peak_jerk_mps3"] < result.before["peak_jerk_mps3"]
    written, png = minimize.write(result, tmp_path / "m.json")
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    loaded = Case.load(written)
    assert loaded.origin["case_sha256"] == case.content_sha256() and loaded.origin["objective"] == "jerk"
    assert "origin" not in loaded.content() and case.origin is None
    assert replay(loaded, trust=True).verdict == "bit-exact"


def test_nothing_milder_within_the_budget_is_said_and_writes_nothing(tmp_path):
    case = origin_case(20.0, 40.0, 1.5, 3.0)
    result = minimize.minimize(case, "peak-decel", budget=2, trust=True)  # the check and the top candidate only
    assert result.case is None and "nothing milder" in result.summary()
    with pytest.raises(minimize.MinimizeError, match="nothing milder"):
        minimize.write(result, tmp_path / "m.json")
    assert not (tmp_path / "m.json").exists()


def test_a_collision_the_follower_is_not_at_fault_for_is_refused():
    spec = dataclasses.replace(suite.get_spec("highway", "attack_12_35"), follower="reference",
                               lead_speed_mps=(1.0, 30.0), lead_accel_mps2=(-9.5, 2.0),
                               follower_accel_mps2=(-2.0, 3.0), friction_values=(1.0,), episode_s=30.0)
    case = record_case(spec, np.r_[np.zeros(25), np.full(700, -9.5)], EpisodeStart(one(1.0), one(25.0), one(15.0)))
    assert case is not None
    with pytest.raises(minimize.MinimizeError, match="not at fault"):
        minimize.minimize(case, "peak-decel", budget=4)
    with pytest.raises(minimize.MinimizeError, match="unknown objective"):
        minimize.minimize(case, "gentle")


def test_cli_minimize_writes_the_case_and_says_what_changed(tmp_path):
    case_path = origin_case(20.0, 40.0, 1.5, 3.0).save(tmp_path / "case.json")
    env = {"PYTHONPATH": str(ROOT / "tests"), "PATH": str(Path(sys.executable).parent)}
    out = subprocess.run([sys.executable, "-m", "mjarl", "minimize", str(case_path), "--budget", "16",
                          "--trust-follower", "--json"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["after"]["peak_decel_mps2"] < result["before"]["peak_decel_mps2"]
    assert Path(result["minimized"]).is_file() and Path(result["plot"]).is_file()
    assert Path(result["minimized"]).name == "case.min-peak-decel.json"


def test_analyze_minimize_minimizes_each_modes_representative(tmp_path):
    folder = tmp_path / "cases"
    folder.mkdir()
    origin_case(20.0, 40.0, 1.5, 3.0).save(folder / "case.json")
    env = {"PYTHONPATH": str(ROOT / "tests"), "PATH": str(Path(sys.executable).parent)}
    out = subprocess.run([sys.executable, "-m", "mjarl", "analyze", str(folder), "--no-media", "--quiet",
                          "--trust-follower", "--minimize", "--budget", "12", "--json"],
                         capture_output=True, text=True, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    (made,) = json.loads(out.stdout)["minimized"]
    assert made["mode"] == 1 and Path(made["minimized"]).parent == folder / "analysis" / "minimized"
    assert made["after"]["peak_decel_mps2"] < made["before"]["peak_decel_mps2"]
    assert replay(Case.load(Path(made["minimized"])), trust=True).verdict == "bit-exact"


def test_a_zoo_case_gets_a_milder_lead_that_replays_with_the_follower_at_fault():
    case = Case.load(ROOT / "tests/data/zoo_cases_abs_40ms/reaction_delay_12_35.json")
    result = minimize.minimize(case, "peak-decel", budget=6)
    assert result.case is not None and result.after is not None
    assert result.after["peak_decel_mps2"] < result.before["peak_decel_mps2"] - 0.5
    assert result.case.follower == case.follower and result.case.friction == case.friction
    assert np.array_equal(result.case.start_state, case.start_state)
    assert replay(result.case).verdict == "bit-exact"
    assert analysis.analyse(result.case)["follower_at_fault"] is True


def test_the_likelihood_objective_raises_the_log_likelihood_per_second():
    case = origin_case(20.0, 40.0, 1.5, 3.0)
    result = minimize.minimize(case, "likelihood", budget=16, trust=True)
    assert result.case is not None and result.after is not None
    assert result.after["log_likelihood_per_s"] > result.before["log_likelihood_per_s"]
    kept = [minimize.figures(c.applied_mps2, 0.04)["log_likelihood_per_s"] for c in result.candidates if c.counts]
    assert result.after["log_likelihood_per_s"] == pytest.approx(max(kept))


def test_the_python_api_minimizes_a_case_file_and_writes_it(tmp_path):
    import mjarl

    case_path = origin_case(20.0, 40.0, 1.5, 3.0).save(tmp_path / "case.json")
    result = mjarl.minimize(case_path, "peak-decel", budget=12, trust=True, out=tmp_path / "m.json")
    assert isinstance(result, minimize.MinimizeResult) and result.case is not None
    assert Case.load(tmp_path / "m.json").origin["case"] == str(case_path.resolve())
    assert (tmp_path / "m.png").is_file()
