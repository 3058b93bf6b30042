"""Issue 12, part B: clean stops, validation up front, follower failures in the data, safe names.

Each probe of the issue is a test here: a signal, a full disk, a follower that raises, NaN or 1e9, a
viewer that is not there, a value out of range. Each failed on main before (a traceback, a half-written
folder, a silent number) and now ends in one line, before anything is simulated or written where the
input was bad, and in a folder that resumes where the trouble came from outside."""

import csv
import errno
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mjarl import suite
from mjarl.cli import main
from mjarl.errors import MjarlError
from mjarl.testing.attack import AttackConfig, AttackRun

TESTS = str(Path(__file__).parent)
sys.path.insert(0, TESTS)
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")])}
SMALL = ["--follower", "weak", "--adversary", "random", "--worlds", "2", "--episode-seconds", "20", "--seed", "3",
         "--quiet"]


def _rows(folder):
    with open(Path(folder) / "episodes.csv", newline="") as f:
        return list(csv.DictReader(f))


def _err_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err  # one line, no traceback
    return err


# --- validation up front -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"initial_headway_s": True}, "initial_headway_s must be a positive number, got True"),
        ({"lead_accel_mps2": (-1e9, 1e9)}, r"lead_accel_mps2 must lie within \[-20.0, 20.0\]"),
        ({"follower_accel_mps2": (-50, 3)}, r"follower_accel_mps2 must lie within \[-20.0, 20.0\]"),
        ({"lead_speed_mps": (True, 30)}, "lead_speed_mps must be a pair"),
        ({"physics_timestep_s": 1e-8}, "at most 1000 are allowed"),
        ({"episode_s": 0.01}, r"shorter than one control step \(0.04 s\)"),
        ({"friction_values": (True,)}, "friction_values must be numbers"),
    ],
)
def test_task_spec_refuses_bools_implausible_ranges_and_hanging_timesteps(kwargs, message):
    with pytest.raises(MjarlError, match=message):
        suite.get_spec("highway", "attack_17_30", **kwargs)
    import gymnasium as gym

    import mjarl  # noqa: F401  (registers the ids)

    with pytest.raises(MjarlError, match=message):  # the gymnasium kwargs share the bounds
        gym.make("mjarl/highway-attack_17_30-v0", **kwargs)


@pytest.mark.parametrize("num_envs", [2.7, True, 0, 10**9])
def test_the_vector_env_refuses_world_counts_that_are_not_whole_or_sane(num_envs):
    from mjarl.envs.gym_env import HighwayVectorEnv

    with pytest.raises(MjarlError, match=r"num_envs must be a positive integer, got .* \(at most 4096\)"):
        HighwayVectorEnv(num_envs=num_envs)


def test_a_batch_that_cannot_be_allocated_is_a_clear_error(monkeypatch):
    import mujoco.batch

    from mjarl.sim.core import WorldBatch

    def bad_alloc(*args, **kwargs):
        raise MemoryError("std::bad_alloc")

    monkeypatch.setattr(mujoco.batch, "Batch", bad_alloc)
    with pytest.raises(MjarlError, match=r"cannot allocate 64 worlds \(MemoryError: std::bad_alloc\); use fewer"):
        WorldBatch(suite.get_spec("highway", "attack_17_30"), 64)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["attack", "--episode-seconds", "0.01"], "shorter than one control step"),
        (["attack", "--actor-lr", "1e9", "--adversary", "paper"], r"actor_lr must be in \(0, 1\]"),
        (["attack", "--rerun-every", "-5"], "--rerun-every must be a non-negative integer, got -5"),
        (["attack", "--worlds", "1000000000"], r"worlds must be a positive integer, got .* \(at most 4096\)"),
        (["attack", "--episodes", "100000000"], "simulated hours, about .* years .* pass --yes"),
        (["campaign", "--jobs", "0", "--no-report"], "jobs must be a positive integer"),
        (["campaign", "--actor-lr", "1e9", "--no-report"], r"actor_lr must be in \(0, 1\]"),
        (["campaign", "--episodes", "10000000", "--no-report"], "pass --yes"),
        (["power", "--jobs", "0"], "jobs must be a positive integer"),
        (["train-follower", "il", "--set", "epochs=-1"], r"epochs must be an integer in \[1, 100000\], got -1"),
        (["train-follower", "il", "--set", "epochs=2.5"], "epochs must be an integer"),
        (["train-follower", "rl", "--set", "actor_lr=1e9"], r"actor_lr must be a number in \(0, 1\]"),
        (["train-follower", "il", "--set", "epochs=five"], "takes a JSON value"),
    ],
)
def test_bad_values_are_refused_before_anything_is_written(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    assert message and __import__("re").search(message, _err_line(capsys))
    assert not out.exists()


def test_a_drive_test_of_1e12_hours_asks_for_yes_and_names_the_estimate(capsys):
    assert main(["drive-test", "reference", "--hours", "1e12"]) == 2
    err = _err_line(capsys)
    assert "1e+12 simulated hours" in err and "years" in err and "pass --yes" in err
    assert main(["drive-test", "reference", "--hours", "nan"]) == 2
    assert "--hours must be a positive number" in _err_line(capsys)


def test_the_a2c_config_has_bounds_of_its_own():
    from mjarl.learn.a2c import A2CConfig

    for bad in ({"actor_lr": 1e9}, {"gamma": 1.5}, {"n_steps": 0}, {"critic_lr": True}):
        with pytest.raises(MjarlError):
            A2CConfig(**bad)


# --- a viewer that is not there -------------------------------------------------------------------------
def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_rerun_url_without_a_viewer_is_refused_before_simulating(capsys, monkeypatch):
    from mjarl.experiments import drive

    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated before checking the viewer")

    monkeypatch.setattr(drive, "drive", no_simulation)
    url = f"rerun+http://127.0.0.1:{_closed_port()}/proxy"
    assert main(["drive", "highway/follow_scripted", "--seconds", "1", "--rerun", url, "--quiet"]) == 2
    err = _err_line(capsys)
    assert f"no Rerun viewer at {url}" in err and "start one with `rerun`" in err


# --- the follower's own trouble -------------------------------------------------------------------------
def test_a_follower_raising_in_act_is_one_line_naming_it(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["attack", *SMALL, "--follower", "followers_for_tests:raiser", "--episodes", "4", "--out", str(out)]
    assert main(argv) == 4  # the follower under test failed: README, "Exit statuses"
    err = _err_line(capsys)
    assert "follower 'raiser' raised RuntimeError in act(): division by zero in my controller" in err


def test_follower_failures_are_a_column_and_counted(tmp_path, capsys):
    # badfollowers-style: NaN in the odd worlds. Before: "4 episodes, 0 collisions", and nothing in the CSV
    # said that half of them ended early.
    out = tmp_path / "run"
    argv = ["attack", *SMALL, "--follower", "followers_for_tests:nan_in_odd_worlds", "--episodes", "8",
            "--out", str(out)]
    assert main(argv) == 0
    rows = _rows(out)
    failed = [r for r in rows if r["follower_failed"] == "1"]
    assert len(rows) == 8 and failed and all(int(r["world"]) % 2 == 1 for r in failed)
    assert all(r["collision"] == "0" and int(r["steps"]) < 500 for r in failed)  # ended early, no collision
    assert all(r["follower_failed"] == "0" for r in rows if int(r["world"]) % 2 == 0)
    assert f"{len(failed)} ended by a follower failure (NaN or inf output)" in capsys.readouterr().out


def test_a_clipped_follower_command_is_counted(tmp_path):
    config = AttackConfig(follower="followers_for_tests:floor_it", episodes=2, worlds=2, episode_s=10.0,
                          adversary="random", seed=1)
    run = AttackRun(config, tmp_path / "run")
    assert run.run(progress=False)
    for row in run.rows():  # 1e9 m/s^2 asked at every step, clipped to 3 m/s^2 at every step
        assert int(row["follower_clipped_steps"]) == int(row["steps"]) > 0
        assert row["follower_failed"] == "0"


# --- a full disk -----------------------------------------------------------------------------------------
def test_a_full_disk_is_one_line_naming_the_file_and_the_run_resumes(tmp_path, capsys, monkeypatch):
    from mjarl.testing.outputs import RunOutputs

    argv = ["attack", *SMALL, "--episodes", "6", "--checkpoint-every", "5"]
    assert main([*argv, "--out", str(tmp_path / "whole")]) == 0
    capsys.readouterr()
    real_append, calls = RunOutputs.append, []

    def append_then_fill_the_disk(self, row):
        calls.append(row)
        if len(calls) > 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_append(self, row)

    monkeypatch.setattr(RunOutputs, "append", append_then_fill_the_disk)
    out = tmp_path / "full"
    assert main([*argv, "--out", str(out)]) == 2  # a folder that takes no more data: README, "Exit statuses"
    err = _err_line(capsys)
    assert f"cannot write {out / 'episodes.csv'}: No space left on device" in err
    assert "free space, then rerun mjarl attack" in err
    monkeypatch.setattr(RunOutputs, "append", real_append)  # space freed
    assert main([*argv, "--out", str(out)]) == 0
    assert _rows(out) == _rows(tmp_path / "whole")


def test_torch_failing_to_write_the_checkpoint_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    import torch

    def inline_container_error(*args, **kwargs):
        raise RuntimeError("[enforce fail at inline_container.cc:664] . unexpected pos 64 vs 0\n"
                           "PytorchStreamWriter failed writing file data/0: file write failed")

    out = tmp_path / "run"
    monkeypatch.setattr(torch, "save", inline_container_error)
    assert main(["attack", *SMALL, "--episodes", "2", "--checkpoint-every", "2", "--out", str(out)]) == 2
    err = _err_line(capsys)
    assert f"cannot write {out / 'checkpoint.pt'}: torch could not write it, is the disk full?" in err
    assert "PytorchStreamWriter failed writing file data/0" in err
    assert not (out / "checkpoint.pt").exists() and not list(out.glob("*.tmp"))


# --- signals ---------------------------------------------------------------------------------------------
def _wait_for_rows(folder: Path, proc, timeout_s: float = 120.0) -> None:
    csv_path = folder / "episodes.csv"
    deadline = time.time() + timeout_s
    while time.time() < deadline and proc.poll() is None:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) > 1:
            return
        time.sleep(0.05)
    raise AssertionError(f"no episode finished in {timeout_s} s (rc {proc.poll()})")


def _stop_and_resume(tmp_path, argv, folder_with_rows, sig, command, group=False):
    """Start `mjarl ARGV`, send `sig` once an episode has finished (to the whole process group, as Ctrl-C in
    a terminal does, if `group`), check the one-line hint, run the hint and return its result."""
    proc = subprocess.Popen([sys.executable, "-m", "mjarl", *argv], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=group)
    _wait_for_rows(folder_with_rows, proc)
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert f"stopped by {signal.Signals(sig).name}" in lines[0]
    hint = lines[0].split("resume with: ", 1)[1]
    assert shlex.split(hint) == ["mjarl", *argv]  # the exact command
    resumed = subprocess.run([sys.executable, "-m", *shlex.split(hint)], env=ENV, capture_output=True, text=True,
                             timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    return resumed


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_attack_checkpoints_and_prints_the_command_that_resumes(tmp_path, sig):
    out = tmp_path / "run"
    argv = ["attack", *SMALL, "--episodes", "40", "--checkpoint-every", "1000", "--out", str(out)]
    resumed = _stop_and_resume(tmp_path, argv, out, sig, "attack")
    assert "40 episodes" in resumed.stdout
    assert sorted(int(r["episode"]) for r in _rows(out)) == list(range(40))


@pytest.mark.parametrize(("sig", "group"), [(signal.SIGTERM, False), (signal.SIGINT, True)])
def test_a_signal_during_a_campaign_checkpoints_every_run_and_resumes(tmp_path, sig, group):
    # SIGTERM to the parent alone (a job scheduler) or SIGINT to the process group (Ctrl-C). Before, the
    # first killed the parent and left its workers running on, orphaned; the second gave tracebacks.
    out = tmp_path / "campaign"
    argv = ["campaign", "--followers", "weak", "--lead-speeds", "17-30", "--seeds", "0", "1", "--episodes", "24",
            "--adversaries", "random", "--worlds", "2", "--jobs", "2", "--no-report", "--quiet", "--out", str(out)]
    runs = [out / "weak" / "v17-30" / "random" / f"seed{s}" for s in (0, 1)]
    resumed = _stop_and_resume(tmp_path, argv, runs[0], sig, "campaign", group=group)
    assert resumed.stdout.count("24 episodes") == 2
    for run in runs:
        assert sorted(int(r["episode"]) for r in _rows(run)) == list(range(24))


@pytest.mark.slow
def test_a_signal_during_a_ray_campaign_stops_it_and_the_rerun_completes(tmp_path):
    """On Ray the tasks are cancelled: each run keeps its last checkpoint and resumes from it, as after a
    kill, so the rerun's rows are still every episode exactly once."""
    pytest.importorskip("ray")
    out = tmp_path / "campaign"
    argv = ["campaign", "--followers", "weak", "--lead-speeds", "17-30", "--seeds", "0", "--episodes", "24",
            "--adversaries", "random", "--worlds", "2", "--jobs", "1", "--ray", "local", "--no-report", "--quiet",
            "--out", str(out)]
    run = out / "weak" / "v17-30" / "random" / "seed0"
    resumed = _stop_and_resume(tmp_path, argv, run, signal.SIGINT, "campaign")
    assert "24 episodes" in resumed.stdout
    assert sorted(int(r["episode"]) for r in _rows(run)) == list(range(24))


# --- names that become paths -----------------------------------------------------------------------------
def test_follower_names_become_safe_file_names():
    from mjarl.agents.followers import file_name

    assert file_name("il") == "il"
    assert file_name("followers_for_tests:coaster") == "followers_for_tests_coaster"  # folders of old campaigns
    assert file_name("/tmp/x/ts.pt") == "_tmp_x_ts.pt"
    assert file_name("..") == "_.." and file_name("") == "_" and file_name(".hidden") == "_.hidden"
    assert "/" not in file_name("/../../x/ts.pt")
    assert len(file_name("a" * 500)) <= 120 and file_name("a" * 500) != file_name("a" * 499)


def test_a_campaign_of_a_torchscript_follower_by_path_and_its_report(tmp_path, capsys):
    # Before: exit 1 at the end, FileNotFoundError 'drive_test_/path/...json' (the name used as a file name).
    import torch

    class Headway(torch.nn.Module):
        def forward(self, x):
            return 0.5 * (x[:, 3] - 2.0) * x[:, 0] / 10.0 + 0.0 * x[:, 1]

    model = tmp_path / "models" / "ts.pt"
    model.parent.mkdir()
    torch.jit.save(torch.jit.script(Headway()), str(model))
    out = tmp_path / "campaign"
    argv = ["campaign", "--followers", str(model), "followers_for_tests:nan_in_odd_worlds", "--lead-speeds", "17-30",
            "--seeds", "0", "--episodes", "4", "--adversaries", "random", "--worlds", "2", "--jobs", "1",
            "--drive-test-hours", "0.01", "--quiet", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    report = (out / "report.md").read_text()
    assert (out / f"drive_test_{str(model).replace('/', '_')}.json").exists()
    assert "episodes ended by a follower failure" in report
    failed = sum(r["follower_failed"] == "1" for r in _rows(out / "followers_for_tests_nan_in_odd_worlds" / "v17-30"
                                                            / "random" / "seed0"))
    assert failed >= 1 and f"{failed} episodes ended by a follower failure" in report
    assert not any(p.name.startswith("drive_test_/") for p in tmp_path.rglob("*"))


def test_row_values_of_the_new_columns_are_whole_numbers(tmp_path):
    run = AttackRun(AttackConfig(follower="weak", episodes=2, worlds=2, episode_s=5.0, adversary="random"),
                    tmp_path / "r")
    assert run.run(progress=False)
    for row in run.rows():
        assert row["follower_failed"] in ("0", "1")
        assert np.isfinite(int(row["follower_clipped_steps"]))


def test_a_campaign_cell_whose_follower_raises_is_one_line_and_the_other_runs_stop_cleanly(tmp_path, capsys):
    out = tmp_path / "campaign"
    argv = ["campaign", "--followers", "followers_for_tests:raiser", "weak", "--lead-speeds", "17-30", "--seeds", "0",
            "--episodes", "400", "--adversaries", "random", "--worlds", "2", "--jobs", "2", "--no-report", "--quiet",
            "--out", str(out)]
    assert main(argv) == 4  # the follower under test failed: README, "Exit statuses"
    assert "follower 'raiser' raised RuntimeError in act()" in _err_line(capsys)
    weak = out / "weak" / "v17-30" / "random" / "seed0"
    if weak.exists():  # it had started: stopped long before its 400 episodes, with a checkpoint to resume from
        assert (weak / "checkpoint.pt").exists() and len(_rows(weak)) < 400


def test_failure_flags_and_clip_counts_resume_exactly(tmp_path):
    # Both live in the arena's checkpoint (`driver_failed`, `driver_clipped`): an episode cut by a checkpoint
    # counts its clipped steps from before and after it.
    for follower in ("followers_for_tests:floor_it", "followers_for_tests:nan_in_odd_worlds"):
        config = AttackConfig(follower=follower, episodes=4, worlds=2, episode_s=10.0, adversary="random", seed=2,
                              checkpoint_every=3)
        whole = AttackRun(config, tmp_path / f"whole_{follower[-5:]}")
        assert whole.run(progress=False)
        parts = tmp_path / f"parts_{follower[-5:]}"
        assert not AttackRun(config, parts).run(progress=False, stop_after=3)
        resumed = AttackRun(config, parts)
        assert resumed.run(progress=False)
        assert resumed.rows() == whole.rows()
        column = "follower_clipped_steps" if "floor_it" in follower else "follower_failed"
        assert any(int(r[column]) > 0 for r in whole.rows())


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_train_follower_stops_cleanly_on_a_signal_with_the_resume_command(tmp_path, signum):
    out = tmp_path / "il"
    proc = subprocess.Popen([sys.executable, "-m", "mjarl", "train-follower", "il", "--out", str(out), "--quiet"],
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (out / "config.json").exists() and time.time() < deadline:  # it has claimed its folder
        time.sleep(0.1)
    time.sleep(1.0)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signum
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"stopped by {signal.Signals(signum).name}" in lines[0]
    assert lines[0].endswith(f"resume with: mjarl train-follower il --out {out} --quiet")
