"""Trust by content (issue 30, item 1): every follower loader reads the file once, hashes those bytes and
loads from them (`mjarl.reading.read_verified`), so a file renamed over a trusted path between the check
and the load is refused, never run. Before, a rename loop ran the evil file in 2 of 14 replays, which
reported bit-exact."""

import dataclasses
import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from mjarl import reading, suite
from mjarl.agents import followers, loaders, trust
from mjarl.errors import MjarlError
from mjarl.sim.core import EpisodeStart, Observation
from mjarl.testing.cases import Case, record_case, replay

TESTS = Path(__file__).parent
GOOD, EVIL = 1.0, -7.0
"""What the good and the evil follower command, m/s^2: the good one collides with a braking lead, the
evil one never does, so an evil run shows as a diverged replay or as its output."""


class Constant(torch.nn.Module):
    """Commands one acceleration whatever it sees."""

    def __init__(self, value: float = 0.0) -> None:
        super().__init__()
        self.value = torch.nn.Parameter(torch.tensor([value]))

    def forward(self, x):
        return self.value.expand(x.shape[0])


@pytest.fixture(autouse=True)
def own_trust_list(tmp_path, monkeypatch):
    monkeypatch.setenv(trust.ENV, str(tmp_path / "trusted.json"))
    monkeypatch.syspath_prepend(str(TESTS))


def _obs(n: int = 3) -> Observation:
    return Observation(follower_speed_mps=np.full(n, 20.0), follower_accel_mps2=np.zeros(n),
                       relative_speed_mps=np.zeros(n), gap_m=np.full(n, 40.0), headway_s=np.full(n, 2.0),
                       lead_speed_mps=np.full(n, 20.0), lead_accel_mps2=np.zeros(n), friction=np.ones(n),
                       collision=np.zeros(n, bool))


class Swapper:
    """A thread that renames copies of `good` and `evil` over `target` in turn, as fast as it can, until
    stopped: every rename is atomic, so the target is always one whole file or the other."""

    def __init__(self, target: Path, good: Path, evil: Path) -> None:
        self.target, self.sources = target, (good, evil)
        self.stop = threading.Event()
        self.swaps = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        tmp = self.target.with_name(self.target.name + ".swap")
        while not self.stop.is_set():
            shutil.copyfile(self.sources[self.swaps % 2], tmp)
            os.replace(tmp, self.target)
            self.swaps += 1

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join()


def _torchscript(path: Path, value: float) -> Path:
    torch.jit.save(torch.jit.script(Constant(value)), str(path))
    return path


def _state_dict(path: Path, value: float) -> Path:
    torch.save(Constant(value).state_dict(), str(path))
    return path


def _safetensors(path: Path, value: float) -> Path:
    from safetensors.torch import save_file

    save_file(Constant(value).state_dict(), str(path))
    return path


def _onnx(path: Path, value: float) -> Path:
    torch.onnx.export(Constant(value), (torch.zeros(2, 4),), str(path), dynamo=False, input_names=["obs"],
                      output_names=["accel"], dynamic_axes={"obs": {0: "n"}, "accel": {0: "n"}})
    return path


FORMATS = {  # (file suffix, writer, the follower name that loads the file at PATH)
    "torchscript": (".pt", _torchscript, "{path}"),
    "onnx": (".onnx", _onnx, "{path}"),
    "state dict": (".pth", _state_dict, "test_trust_by_content:Constant@{path}"),
    "safetensors": (".safetensors", _safetensors, "test_trust_by_content:Constant@{path}"),
}


@pytest.mark.parametrize("kind", sorted(FORMATS))
def test_every_loader_records_the_hash_of_the_bytes_it_runs_while_the_file_is_swapped(tmp_path, kind):
    """Loads while a thread renames a good and an evil file over the path: every follower that loads is
    the good one with the good hash or the evil one with the evil hash, never one with the other's hash
    (a hash of one read and a load of another). Pinned to the good hash, the evil one never loads."""
    if kind == "onnx":
        pytest.importorskip("onnxruntime")
    if kind == "safetensors":
        pytest.importorskip("safetensors")
    suffix, write, pattern = FORMATS[kind]
    good, evil = write(tmp_path / f"good{suffix}", GOOD), write(tmp_path / f"evil{suffix}", EVIL)
    digests = {reading.read_verified(good).sha256: GOOD, reading.read_verified(evil).sha256: EVIL}
    target = tmp_path / f"model{suffix}"
    shutil.copyfile(good, target)
    good_sha = reading.read_verified(good).sha256
    name = pattern.format(path=target)
    seen, refused = set(), 0
    with Swapper(target, good, evil) as swapper:
        for i in range(2000):
            if i >= 40 and len(seen) == 2:
                break  # both files loaded, each with its own hash: the swaps reached the loader
            pinned = i % 2 == 0 and kind in ("torchscript", "onnx")  # a file follower's pin: path@<sha256>
            try:
                driver = followers.load(followers.pinned(name, good_sha) if pinned else name)
            except MjarlError:
                refused += 1  # a pin that the swapped-in bytes do not match
                continue
            output = float(np.asarray(driver.act(_obs()))[0])
            sha = driver.inner.card["sha256"]
            assert digests[sha] == output, (i, sha[:12], output)  # the hash is of the bytes that run
            assert not (pinned and output == EVIL), i
            seen.add(output)
    assert seen == {GOOD, EVIL}, (seen, swapper.swaps, refused)  # the swaps reached the loader


def _good_case(folder: Path) -> tuple[Path, Path]:
    """A case recorded with the good TorchScript follower at `folder/model.pt`, which the user trusts."""
    model = _torchscript(folder / "model.pt", GOOD)
    spec = dataclasses.replace(suite.get_spec("highway", "attack_12_35"), follower=str(model), friction_values=(0.7,),
                               episode_s=20.0)
    one = lambda v: np.array([v])  # noqa: E731
    case = record_case(spec, np.r_[np.zeros(10), np.full(480, -6.0)], EpisodeStart(one(0.7), one(30.0), one(30.0)))
    assert case is not None
    trust.add(model)
    return case.save(folder / "case.json"), model


def test_the_swap_between_check_and_load_is_refused_never_run(tmp_path, monkeypatch):
    """The exact race, made certain: the evil file is renamed over the trusted path right after the trust
    check passed on the good bytes. The replay refuses it; before, it ran the evil file."""
    case_path, model = _good_case(tmp_path)
    evil = _torchscript(tmp_path / "evil.pt", EVIL)
    assert replay(Case.load(case_path)).verdict == "bit-exact"
    from mjarl.testing import cases

    checked = cases.check_recorded

    def check_then_swap(*args, **kwargs):
        name = checked(*args, **kwargs)
        os.replace(evil, model)  # after the check, before the load
        return name

    monkeypatch.setattr(cases, "check_recorded", check_then_swap)
    with pytest.raises(followers.FollowerError, match="corrupted or was replaced"):
        replay(Case.load(case_path))


def test_replays_under_a_rename_loop_are_bit_exact_or_refused_never_the_evil_file(tmp_path):
    """The probe of the issue: replays of a trusted TorchScript's case while a thread renames a good and an
    evil file over it. Each replay is bit-exact (the good file ran) or refused; none diverged (the evil
    file never brakes into this case's collision)."""
    case_path, model = _good_case(tmp_path)
    good = tmp_path / "good.pt"
    shutil.copyfile(model, good)
    evil = _torchscript(tmp_path / "evil.pt", EVIL)
    outcomes: dict[str, int] = {}
    with Swapper(model, good, evil):
        for _ in range(14):
            try:
                outcome = replay(Case.load(case_path)).verdict
            except MjarlError:
                outcome = "refused"
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
    assert set(outcomes) <= {"bit-exact", "refused"}, outcomes
    assert outcomes.get("refused"), outcomes  # the evil file was at the path during some of them


def test_weights_with_a_card_load_only_the_bytes_the_card_and_the_pin_name(tmp_path):
    """Trained weights (a card beside them): the card's hash and a pin are checked on the bytes loaded."""
    from mjarl.agents.learned import SHIPPED

    for name in ("il.pt", "il.json"):
        shutil.copyfile(SHIPPED / name, tmp_path / name)
    path = tmp_path / "il.pt"
    sha = reading.read_verified(path).sha256
    assert followers.load(f"{path}@{sha}").inner.card["sha256"] == sha
    with pytest.raises(MjarlError, match="pinned"):
        followers.load(f"{path}@{'0' * 64}")
    shutil.copyfile(SHIPPED / "rl.pt", path)  # other weights under the card's name
    with pytest.raises(MjarlError, match="corrupted or was replaced"):
        followers.load(str(path))


def test_read_verified_checks_what_it_read(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"abc")
    got = reading.read_verified(path, pinned=None)
    assert got.data == b"abc" and got.sha256 == trust.file_sha256(path)
    with pytest.raises(reading.VerifyError, match="pinned 000000000000"):
        reading.read_verified(path, pinned="0" * 64)
    with pytest.raises(reading.VerifyError, match="does not exist"):
        reading.read_verified(tmp_path / "missing.bin")
    assert loaders.verified_bytes(path, got.sha256).data == b"abc"
