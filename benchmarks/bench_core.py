"""Control steps per second of the batched core next to a bare `mj_step` loop of the same model.

    python benchmarks/bench_core.py [--worlds 1 16 64 256] [--seconds 3] [--threads 1]

Both are measured in one run on the same compiled model; the ratio is what to compare across machines
(this one is shared and noisy). A control step is 40 ms: 8 MuJoCo substeps of 5 ms.
"""

from __future__ import annotations

import argparse
import copy
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjarl import suite  # noqa: E402
from mjarl.core import EpisodeStart, SimArrays, WorldBatch, write_start  # noqa: E402
from mjarl.vehicle import load_highway  # noqa: E402


def _start(num_worlds: int, spec) -> EpisodeStart:
    rng = np.random.default_rng(0)
    return EpisodeStart(friction=rng.choice(spec.friction_values, num_worlds),
                        speed_mps=rng.uniform(20, 30, num_worlds), gap_m=np.full(num_worlds, 1000.0))


def bare_mj_step(seconds: float, spec) -> float:
    """Control steps/s of one world stepped by `mj_step` in a Python loop, nothing else (both cars
    rolling at speed, as in the core's runs)."""
    model = copy.copy(load_highway().model)
    data = mujoco.MjData(model)
    write_start(load_highway(), SimArrays.of_mjdata(model, data), np.array([0]), _start(1, spec))
    substeps = spec.substeps
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(100):
            mujoco.mj_step(model, data, substeps)
        steps += 100
    return steps / (time.perf_counter() - start)


def batched(num_worlds: int, seconds: float, nthread: int, spec, physics_only: bool) -> float:
    """World control steps/s of WorldBatch.step (limits, controller, physics, observations), or of
    its `Batch.step` alone."""
    worlds = WorldBatch(spec, num_worlds, nthread=nthread)
    worlds.reset(np.arange(num_worlds), _start(num_worlds, spec))
    commands = np.random.default_rng(1).uniform(-1.0, 1.0, size=(64, num_worlds))
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for k in range(64):
            if physics_only:
                worlds.batch.step(nstep=spec.substeps)
            else:
                worlds.step(commands[k], commands[63 - k])
        steps += 64
    return steps * num_worlds / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", type=int, nargs="+", default=[1, 16, 64, 256])
    parser.add_argument("--seconds", type=float, default=3.0, help="measuring time per row")
    parser.add_argument("--threads", type=int, default=1, help="Batch threads")
    args = parser.parse_args()
    spec = suite.get_spec("highway", "attack_12_35")
    bare = bare_mj_step(args.seconds, spec)
    print(f"cores: {os.cpu_count()}  mujoco {mujoco.__version__}  substeps/control step: {spec.substeps}")
    print(f"{'what':<44}{'control steps/s':>16}{'ratio to bare':>15}")
    print(f"{'bare mj_step loop, 1 world':<44}{bare:>16,.0f}{1.0:>15.2f}")
    for n in args.worlds:
        for physics_only, label in ((True, "Batch.step only"), (False, "batched core")):
            rate = batched(n, args.seconds, args.threads, spec, physics_only)
            what = f"{label}, {n} worlds, {args.threads} thread(s)"
            print(f"{what:<44}{rate:>16,.0f}{rate / bare:>15.2f}")


if __name__ == "__main__":
    main()
