"""Control steps per second of each layer of the closed loop, as ratios measured in one run
(see mjarl/experiments/bench.py; the same as `mjarl bench`).

    python benchmarks/bench_core.py [--worlds 1 16 64 256] [--seconds 2] [--threads 1]
    python benchmarks/bench_core.py --smoke     # 1 and 2 worlds, the fewest rounds: that it runs
"""

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before torch is imported (by mjarl.experiments.bench)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from mjarl.experiments import bench  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", type=int, nargs="+", default=[1, 16, 64, 256])
    parser.add_argument("--seconds", type=float, default=2.0, help="measuring time per cell")
    parser.add_argument("--threads", type=int, default=1, help="Batch threads")
    parser.add_argument("--smoke", action="store_true", help="1 and 2 worlds, no measuring time (CI)")
    args = parser.parse_args(argv)
    if args.smoke:
        args.worlds, args.seconds = [1, 2], 0.0
    print(bench.run(tuple(args.worlds), args.seconds, args.threads))


if __name__ == "__main__":
    main()
