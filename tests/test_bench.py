"""`mjarl bench` measures every layer on the physics workload of the attack run it records."""

import numpy as np
import pytest

from mjarl.episodes.arena import Arena
from mjarl.experiments import bench


def test_recorded_steps_resimulate_the_attack_runs_physics_exactly(tmp_path):
    layers = bench._Layers(3, nthread=1, out=str(tmp_path))
    recording = layers.recording
    for _ in range(2):
        layers.e()  # two rollouts, recorded
    assert len(recording) == 2 * layers.run.adversary.steps_per_collect
    worlds = Arena(bench._spec(), 3, seed=0).worlds
    checked = 0
    for k in range(len(recording) - 1):
        if np.any(recording.state[k + 1][:, 0] <= recording.state[k][:, 0]):
            continue  # a world restarted between these steps (the state's first entry is its time)
        recording.restore(worlds, k)
        worlds.batch.step(nstep=worlds.spec.substeps)
        qpos_qvel = slice(1, 1 + 2 * 14)  # the state's time, then qpos and qvel
        np.testing.assert_array_equal(worlds.batch.state[:, qpos_qvel], recording.state[k + 1][:, qpos_qvel])
        checked += 1
    assert checked >= 30


def test_bench_reports_every_layer_as_a_ratio_to_the_physics():
    rates = bench.layers(2, seconds=0.2)
    assert set(rates) == {"a", "b", "c", "d", "e"}
    assert all(r > 0 for r in rates.values())
    table = bench.run(worlds=(2,), seconds=0.1).splitlines()
    assert table[2].split()[0] == "2" and len(table[2].split()) == 11


def test_bench_refuses_bad_world_counts(capsys):
    from mjarl.cli import main

    assert main(["bench", "--worlds", "0"]) == 2
    assert "positive integers" in capsys.readouterr().err


def test_bench_grid_prints_both_configurations_and_their_ratio(capsys):
    """`mjarl bench --grid`: alone at the legacy physics, packed at both; then what users run (`paper` and
    `strong` against `rl` and a TorchScript MLP, alone and packed at the default physics); the split of the
    gain and the ratio last, from measured rates (no threshold: the machine is shared)."""
    import os

    from mjarl.agents import trust
    from mjarl.cli import main

    trust_list = trust.trust_file()
    listed = trust_list.read_bytes() if trust_list.exists() else None
    assert main(["bench", "--grid", "--learners", "2", "--seconds", "0.1"]) == 0
    out = capsys.readouterr().out.splitlines()
    headers = [i for i, line in enumerate(out) if line.startswith("configuration ")]
    assert len(headers) == 2 and out[headers[1] - 1].startswith("what users run: ")
    first = _rows(out[headers[0] + 1:headers[1] - 1])
    assert list(first) == ["one learner per Batch, locking 5 ms", "2 packed, locking 5 ms", "2 packed, abs 40 ms"]
    users = _rows(out[headers[1] + 1:-2])
    assert list(users) == [f"{method} + {follower}, {how}, abs 40 ms" for method in ("paper", "a2c", "strong")
                           for follower in ("rl", "TS MLP") for how in ("alone", "2 packed")]
    for numbers in (*first.values(), *users.values()):
        per_hour, steps_per_s, share, overhead, _ = numbers
        assert per_hour > 0 and steps_per_s > 0 and overhead > 0 and 0 < share < 1
    assert out[-2].startswith("packing alone: ") and out[-2].endswith("x")
    last = out[-1].split()
    assert last[:4] == ["ratio", "packed", "/", "alone:"] and last[5:7] == ["(peak", "memory"] and last[-1] == "MiB)"
    ratio = float(last[4])
    assert ratio == pytest.approx(first["2 packed, abs 40 ms"][0] / first["one learner per Batch, locking 5 ms"][0],
                                  rel=0.01)
    # the MLP file was trusted on a list of the bench's own, not on the user's
    assert os.environ[trust.ENV] == str(trust_list)
    assert (trust_list.read_bytes() if trust_list.exists() else None) == listed
    assert main(["bench", "--grid", "--learners", "17"]) == 2


def _rows(lines: list[str]) -> dict[str, list[float]]:
    """A table's rows: {label: [episodes/core-hour, world-steps/s, physics share, overhead, RSS added]}."""
    rows = {}
    for line in lines:
        label, numbers = line[:44].strip(), line[44:].split()
        assert len(numbers) == 5, line
        rows[label] = [float(n.replace(",", "")) for n in numbers]
    return rows
