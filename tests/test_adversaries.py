"""Attack methods behind one interface: `paper` is the A2C of mjarl 0.1.0 bit for bit, every method writes
the same run folder and resumes exactly, bad names and budgets are refused, and the strong method finds a
collision that is there to find."""

import csv
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from mjarl.cli import main
from mjarl.errors import MjarlError
from mjarl.files import RunFolderError
from mjarl.sim.spec import LEGACY_PHYSICS
from mjarl.testing import methods
from mjarl.testing.attack import AttackConfig, AttackRun
from mjarl.testing.cases import Case, replay
from mjarl.testing.methods.strong import StrongConfig
from mjarl.testing.records import COLUMNS, FOLLOWER_COLUMNS

sys.path.insert(0, str(Path(__file__).parent))
DATA = Path(__file__).parent / "data"


def _csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _as_recorded(rows, recorded):
    """`rows` cut to the columns of the `recorded` rows (mjarl 0.1.0 wrote the first eleven of today's): the
    recorded columns must match exactly, and today's rows have every column, the added ones of a follower
    that never failed and was never clipped (`new_from`: the first row written today)."""
    assert all(list(r) == list(COLUMNS) for r in rows)
    assert list(recorded[0]) == [c for c in COLUMNS if c not in FOLLOWER_COLUMNS]
    return [{k: r[k] for k in recorded[0]} for r in rows]


def _followers_clean(rows, new_from=0):
    return all(r[c] == "0" for r in rows[new_from:] for c in FOLLOWER_COLUMNS)


def test_the_method_list_names_every_method_once():
    assert list(methods.names()) == ["paper", "a2c", "random", "scripted", "cem", "strong"]
    assert set(methods.descriptions()) == set(methods.names())
    assert methods.DEFAULT == "strong"


@pytest.mark.parametrize("method", ["a2c", "random", "scripted", "cem", "strong"])
def test_every_method_writes_the_run_format_and_resumes_exactly(tmp_path, method):
    config = AttackConfig(
        follower="weak",
        lead_speed_mps=(12.0, 35.0),
        episodes=6,
        worlds=3,
        episode_s=40.0,
        seed=4,
        adversary=method,
        checkpoint_every=7,
    )
    whole = AttackRun(config, tmp_path / "whole")
    assert whole.run(progress=False)
    interrupted = AttackRun(config, tmp_path / "parts")
    assert not interrupted.run(progress=False, stop_after=7)
    # A fresh process would build a fresh run object from the folder alone.
    resumed = AttackRun(config, tmp_path / "parts")
    assert 0 < resumed.finished < 6 or resumed.updates == 7
    assert resumed.run(progress=False)
    assert resumed.rows() == whole.rows()
    assert sorted(int(r["episode"]) for r in whole.rows()) == list(range(6))
    assert json.loads((tmp_path / "whole" / "config.json").read_text())["adversary"] == method


def test_unknown_methods_and_bad_budgets_are_refused(tmp_path, capsys):
    known = "paper, a2c, random, scripted, cem, strong"
    with pytest.raises(MjarlError, match=f"unknown adversary 'nope'; available: {known}"):
        AttackConfig(adversary="nope")
    for bad in (
        {"episodes": 0},
        {"episodes": -3},
        {"worlds": 0},
        {"episodes": 2.5},
        {"episode_s": 0.0},
        {"friction": 0.1},
    ):
        with pytest.raises(MjarlError):
            AttackConfig(**bad)
    assert main(["attack", "--adversary", "nope", "--out", str(tmp_path / "a")]) == 2
    assert "unknown adversary 'nope'" in capsys.readouterr().err
    assert main(["attack", "--episodes", "0", "--out", str(tmp_path / "b")]) == 2
    assert "episodes must be a positive integer" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_adversaries_lists_every_method(capsys):
    assert main(["adversaries"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in lines] == list(methods.names())


@pytest.mark.parametrize(("follower", "friction"), [("reaction_delay", 0.4), ("acc_iso15622", 1.0)])
def test_a_short_strong_run_finds_the_collision_of_a_crashable_zoo_follower(tmp_path, follower, friction):
    # CI-sized: a fixed friction, 120 s episodes. Both followers are crashable in [12, 35] (docs/zoo.md): the
    # slow reactor on a slippery road, the ACC (3.5 m/s^2 of braking) where the lead can brake at 6.
    config = AttackConfig(
        follower=follower,
        lead_speed_mps=(12.0, 35.0),
        episodes=32,
        worlds=8,
        episode_s=120.0,
        seed=0,
        adversary="strong",
        friction=friction,
        stop_at_first_collision=True,
    )
    run = AttackRun(config, tmp_path / "run")
    assert run.run(progress=False)
    assert run.collisions >= 1, f"no collision in {run.finished} episodes"
    case = Case.load(next((tmp_path / "run" / "cases").glob("*.json")))
    assert case.adversary is None and case.friction == friction
    result = replay(case, trust=True)  # a test follower (module:factory): trusted here
    assert result.bit_exact and result.collided


def test_a_paper_run_of_the_torch_learner_is_refused_naming_its_numerics(tmp_path):
    # tests/data/paper_0_1_partial_run: mjarl 0.1.0's AttackRun(rl, [12, 35], 12 episodes, 4 worlds, 20 s,
    # seed 0, checkpoint_every=40).run(stop_after=40), interrupted after 4 episodes. Its learner was torch's
    # (paper v1), whose numbers depend on the CPU: today's (paper v2) must not continue it, nor mix its rows.
    import shutil

    folder = tmp_path / "run"
    shutil.copytree(DATA / "paper_0_1_partial_run", folder)
    (folder / "cases").mkdir()
    def files_of(folder):  # the lock file (.mjarl.lock) aside: it is the claim, not the run
        return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file() and p.name != ".mjarl.lock"}

    before = files_of(folder)
    config = AttackConfig(follower="rl", lead_speed_mps=(12.0, 35.0), episodes=12, worlds=4, episode_s=20.0, seed=0,
                          checkpoint_every=40, adversary="paper", physics=LEGACY_PHYSICS)
    with pytest.raises(RunFolderError, match=r"adversary_version \(folder: paper v1 \(torch's numerics, mjarl 0.4 "
                                             r"and before\), asked: paper v2\)"):
        AttackRun(config, folder)
    assert files_of(folder) == before, "nothing was written"
    with pytest.raises(MjarlError, match="resume it with --adversary paper"):
        AttackRun(dataclasses.replace(config, adversary="strong"), folder)


def _strong_on(follower="acc_iso15622", worlds=4, seed=0):
    from mjarl.episodes.arena import Arena

    spec = AttackConfig(follower=follower, lead_speed_mps=(12.0, 30.0), worlds=worlds, episode_s=300.0).spec()
    arena = Arena(spec, worlds, seed=seed)
    return arena, methods.make("strong", arena, seed)


def test_strong_drives_each_drawn_manoeuvre_for_its_repeats_and_scores_them_together():
    arena, strong = _strong_on()
    repeats = strong.config.repeats
    drawn, scored = [], []
    draw, score = strong._draw, strong._manoeuvre_scored
    strong._draw = lambda rows: (drawn.append(rows.copy()), draw(rows))[1]
    strong._manoeuvre_scored = lambda rows: (scored.append(rows.copy()), score(rows))[1]
    thetas = [[t.copy()] for t in strong.machine.theta]  # the parameters of every cycle each world started
    set_params = strong.machine.set_params

    def spy(rows, theta):
        for row, t in zip(rows, theta, strict=True):
            thetas[row].append(t.copy())
        set_params(rows, theta)

    strong.machine.set_params = spy
    for _ in range(370):  # 370 chunks of 20 control steps: 296 s, all within every world's first episode
        strong.collect()
    assert max(len(c) for c in thetas) > repeats, [len(c) for c in thetas]
    for cycles in thetas:
        blocks = [cycles[i : i + repeats] for i in range(0, len(cycles), repeats)]
        assert all(np.array_equal(block[0], t) for block in blocks for t in block)
        assert all(not np.array_equal(a[0], b[0]) for a, b in zip(blocks, blocks[1:], strict=False))
    n_drawn = sum(len(r) for r in drawn)
    assert n_drawn == sum(-(-len(c) // repeats) - 1 for c in thetas)  # one draw per block (the first: at start)
    finished = sum(len(c) >= repeats + 2 for c in thetas)  # worlds whose block's last cycle is over
    assert finished and sum(len(r) for r in scored) >= finished, [len(c) for c in thetas]


def test_a_strong_checkpoint_of_mjarl_0_3_is_refused_with_a_clear_error():
    _, strong = _strong_on()
    state = strong.state_dict()
    strong.load_state_dict(state)  # today's own checkpoint loads
    del state["scoring"]  # what a 0.3.0 checkpoint lacks
    with pytest.raises(methods.AdversaryError, match="cannot resume it: run in a new folder"):
        strong.load_state_dict(state)


def test_strong_config_refuses_non_positive_repeats():
    for bad in (0, -1, 1.5):
        with pytest.raises(methods.AdversaryError, match="repeats must be a positive integer"):
            StrongConfig(repeats=bad)


def test_a_strong_run_folder_of_mjarl_0_3_is_refused_naming_the_version(tmp_path):
    config = AttackConfig(follower="acc_iso15622", episodes=2, worlds=2, episode_s=20.0, adversary="strong")
    card = config.card()
    assert card["adversary_version"] == methods.get("strong").version
    del card["adversary_version"]  # the card mjarl 0.3 wrote
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_text(json.dumps(card))
    with pytest.raises(RunFolderError, match=r"adversary_version \(folder: v3 or earlier .*asked: strong v4\)"):
        AttackRun(config, tmp_path / "run")
    other = AttackConfig(follower="acc_iso15622", episodes=2, worlds=2, episode_s=20.0, adversary="scripted")
    assert "adversary_version" not in other.card()  # unchanged methods keep the cards they wrote


def test_a_scripted_run_interrupted_under_mjarl_0_3_resumes_to_its_uninterrupted_rows(tmp_path):
    # `scripted` never acts on its cycle scores, so 0.4's new scoring window does not stop its 0.3 folders
    # from resuming: a checkpoint laid out as 0.3's (its scoring entries, no "scoring" tag) resumes exactly.
    import torch

    from mjarl.testing import checkpoint

    config = AttackConfig(follower="weak", lead_speed_mps=(12.0, 35.0), episodes=6, worlds=3, episode_s=40.0,
                          seed=4, adversary="scripted", checkpoint_every=7)
    whole = AttackRun(config, tmp_path / "whole")
    assert whole.run(progress=False)
    assert not AttackRun(config, tmp_path / "parts").run(progress=False, stop_after=7)
    state = checkpoint.load(tmp_path / "parts" / "checkpoint.pt")
    extra = state["adversary"]
    n = len(extra.pop("window_open"))
    for key in [k for k in extra if k.startswith("window_")] + ["scoring", "cycle_tag"]:
        del extra[key]
    extra["cycle_min_headway_s"] = torch.full((n,), float("inf"), dtype=torch.float64)
    extra["cycle_max_closing_mps"] = torch.zeros(n, dtype=torch.float64)
    checkpoint.save(tmp_path / "parts" / "checkpoint.pt", state)
    resumed = AttackRun(config, tmp_path / "parts")
    assert resumed.run(progress=False)
    assert resumed.rows() == whole.rows()
