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
    """`mjarl bench --grid`: alone at the legacy physics, packed at both, the split of the gain and the
    ratio, from measured rates (no threshold: the machine is shared)."""
    from mjarl.cli import main

    assert main(["bench", "--grid", "--learners", "2", "--seconds", "0.1"]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = {line.split("  ")[0]: line for line in out if "Batch" in line or "packed," in line}
    assert set(rows) == {"one learner per Batch, locking 5 ms", "2 packed, locking 5 ms", "2 packed, abs 40 ms"}
    ratio = float(out[-1].split(":")[1].split()[0])
    rates = [float(rows[k].split()[-5].replace(",", "")) for k in ("one learner per Batch, locking 5 ms",
                                                                    "2 packed, abs 40 ms")]
    assert ratio == pytest.approx(rates[1] / rates[0], rel=0.01)
    assert main(["bench", "--grid", "--learners", "17"]) == 2
