"""The Python API speaks Python (issue 30, item 6): `mjarl.replay` takes the result `mjarl.attack` just
made in this process, its refusals name `follower=` and `trust=True`, an ONNX model without a dynamic
batch axis gets a one-line fix, and `mjarl.gate` and the pytest plugin run the gate."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

import mjarl
from mjarl.agents import followers, trust
from mjarl.api import messages

TESTS = Path(__file__).parent
CORPUS = TESTS / "data" / "zoo_cases_abs_40ms"
RUN = dict(worlds=4, episodes=4, episode_s=40.0, adversary="strong", seed=3)

sys.path.insert(0, str(TESTS))
from userpkg import wrappers  # noqa: E402


@pytest.fixture(autouse=True)
def own_trust_list(tmp_path, monkeypatch):
    monkeypatch.setenv(trust.ENV, str(tmp_path / "trusted.json"))
    monkeypatch.syspath_prepend(str(TESTS))


@pytest.mark.parametrize("form", ["factory", "class@weights"])
def test_replay_takes_the_result_of_an_attack_in_the_same_process(tmp_path, form, monkeypatch):
    """Before, `mjarl.replay(result)` refused the cases of the `module:factory` it had just attacked."""
    if form == "factory":
        name = "userpkg.wrappers:weak?brake=1.0&label=api"
    else:
        pytest.importorskip("safetensors")
        from safetensors.torch import save_file

        save_file(wrappers.trained().state_dict(), str(tmp_path / "w.safetensors"))
        name = f"userpkg.wrappers:WeakNet@{tmp_path / 'w.safetensors'}?hidden=16"
    monkeypatch.setattr(followers, "_NAMED_CODE", set())  # named nowhere before this test
    result = mjarl.attack(name, out=tmp_path / "run", **RUN)
    assert result.cases, "a follower braking at 1 m/s^2 at most is hit by a lead braking at 6"
    replayed = mjarl.replay(result)
    assert [r.replay.verdict for r in replayed] == ["bit-exact"] * len(result.cases)


def test_a_refusal_from_the_api_names_follower_and_trust_not_flags(tmp_path, monkeypatch):
    result = mjarl.attack("userpkg.wrappers:weak?brake=1.0&label=api", out=tmp_path / "run", **RUN)
    monkeypatch.setattr(followers, "_NAMED_CODE", set())  # as in another process: the factory was not named
    with pytest.raises(followers.FollowerError) as err:
        mjarl.replay(result)
    text = str(err.value)
    assert "follower=NAME" in text and "trust=True" in text and "--" not in text, text


def test_pythonic_rewrites_every_flag_the_library_names():
    text = ("the case names the follower file 'x.pt' (SHA-256 ab...), which you have not trusted: If you trust it, "
            "run `mjarl trust x.pt` (or name it with --follower, or pass --trust-follower)")
    said = messages.pythonic(text)
    assert "trust=True" in said and "mjarl.agents.trust.add('x.pt')" in said and "--" not in said
    assert messages.pythonic("Name the file where it is now with --follower PATH").endswith("follower=PATH")


def test_an_onnx_model_with_a_fixed_batch_gets_a_one_line_fix(tmp_path):
    pytest.importorskip("onnxruntime")
    path = tmp_path / "fixed.onnx"
    torch.onnx.export(wrappers.trained(), (torch.zeros(2, 4),), str(path), dynamo=False, input_names=["obs"],
                      output_names=["accel"])  # no dynamic_axes: the batch is fixed at 2
    with pytest.raises(followers.FollowerError) as err:
        followers.load(str(path))
    text = str(err.value)
    assert "\n" not in text and "fixed batch size of 2" in text and "dynamic_axes={'obs': {0: 'batch'}}" in text


def test_gate_from_python_gives_the_cli_outcomes(tmp_path):
    clean = mjarl.gate("idm", CORPUS, episodes=0)
    assert clean.passed and clean.exit_status == 0 and len(clean.checks) == 5
    crash = mjarl.gate("reaction_delay", CORPUS, episodes=0)
    assert crash.exit_status == 1 and crash.failures == 2
    broken = mjarl.gate("followers_for_tests:broken_factory", episodes=2, worlds=2, episode_s=10.0)
    assert broken.exit_status == 4 and broken.errors == 1 and "<error" in broken.junit_xml()


def test_the_pytest_plugin_runs_one_test_per_case_failures_and_errors_apart(tmp_path):
    (tmp_path / "cases").mkdir()
    for name in ("il_flaw_12_35.json", "acc_iso15622_12_30.json"):
        shutil.copy(CORPUS / name, tmp_path / "cases" / name)
    (tmp_path / "conftest.py").write_text('pytest_plugins = ["mjarl.api.pytest_plugin"]\n')
    (tmp_path / "test_gate.py").write_text(textwrap.dedent(f"""
        import pytest

        @pytest.mark.mjarl_gate(follower="reaction_delay", cases={str(tmp_path / 'cases')!r})
        def test_crashing(mjarl_case):
            mjarl_case.check()

        @pytest.mark.mjarl_gate(follower="followers_for_tests:raiser", cases={str(tmp_path / 'cases')!r})
        def test_raising(mjarl_case):
            mjarl_case.check()
    """))
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rA", str(tmp_path)],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300,
                         env={**__import__("os").environ, "PYTHONPATH": str(TESTS)})
    out = run.stdout
    assert "PASSED test_gate.py::test_crashing[acc_iso15622_12_30.json]" in out, out[-3000:]
    assert "FAILED test_gate.py::test_crashing[il_flaw_12_35.json]" in out, out[-3000:]
    assert "ERROR test_gate.py::test_raising[il_flaw_12_35.json]" in out, out[-3000:]
    assert "1 failed, 1 passed, 2 errors" in out, out[-3000:]
