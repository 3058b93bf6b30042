"""One pack's control-step rate under two checkouts of mjarl, interleaved (issue 32: the compiled kernels
against their branch point, on a machine other jobs share): each round runs, for each checkout in turn, a
fresh process (`PYTHONPATH=<checkout>`) that builds `benchmarks/profile_pack.py`'s pack (16 runs of 16
worlds, followers il and rl, the paper's speed ranges, abs 40 ms) of `--method`, collects once to warm
up, then times `--collects` collects by CPU time (`time.process_time`) and wall time. Prints the best of
the rounds per checkout, in world control steps per CPU second and per wall second.

    python benchmarks/pack_ab.py CHECKOUT_A CHECKOUT_B [--method paper] [--rounds 3] [--collects 10] [--smoke]
    python benchmarks/pack_ab.py CHECKOUT_A CHECKOUT_B --method strong --followers mlp   # bench --grid's TS MLP
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

CHILD = """
import json, sys, tempfile, time
sys.path.insert(0, sys.argv[1])
import torch
torch.set_num_threads(1)  # as every attack run (`mjarl.testing.attack.run_until_done`)
import profile_pack
method, runs, worlds, collects = sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
followers = tuple(sys.argv[6].split(","))
with tempfile.TemporaryDirectory() as out:
    pack = profile_pack._pack(method, runs, worlds, out, followers)
    pack.collect()
    cpu, wall = time.process_time(), time.perf_counter()
    for _ in range(collects):
        pack.collect()
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    steps = runs * worlds * collects * pack.runs[0].adversary.steps_per_collect
import mjarl
print(json.dumps({"mjarl": mjarl.__file__, "steps": steps, "cpu": cpu, "wall": wall}))
"""


def run_once(checkout: Path, method: str, runs: int, worlds: int, collects: int,
             followers: tuple[str, ...] = ("il", "rl")) -> dict:
    # -P: the working directory is not put first on sys.path, so a checkout run from has no say
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    done = subprocess.run([sys.executable, "-P", "-c", CHILD, str(checkout / "benchmarks"), method, str(runs),
                           str(worlds), str(collects), ",".join(followers)], env=env, capture_output=True, text=True,
                          timeout=1200, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{checkout}: {done.stderr[-2000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert Path(result["mjarl"]).resolve().is_relative_to(checkout.resolve()), result["mjarl"]
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkouts", nargs="*", type=Path, help="two checkouts (default: this one, twice)")
    parser.add_argument("--method", default="paper")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--collects", type=int, default=10)
    parser.add_argument("--followers", nargs="+", default=["il", "rl"],
                        help="followers in turn; mlp: `mjarl bench --grid`'s TorchScript MLP")
    parser.add_argument("--smoke", action="store_true", help="2 runs of 4 worlds, 1 collect, 1 round")
    args = parser.parse_args()
    here = Path(__file__).resolve().parents[1]
    checkouts = args.checkouts or [here, here]
    runs, worlds = (2, 4) if args.smoke else (16, 16)
    rounds, collects = (1, 1) if args.smoke else (args.rounds, args.collects)
    best: dict[int, dict] = {}
    for _ in range(rounds):
        for i, checkout in enumerate(checkouts):
            r = run_once(checkout, args.method, runs, worlds, collects, tuple(args.followers))
            if i not in best or r["cpu"] < best[i]["cpu"]:
                best[i] = r
    print(f"`{args.method}` against {' and '.join(args.followers)}, {runs} runs of {worlds} worlds, "
          f"{collects} collects, best of {rounds} interleaved rounds")
    print("| checkout | world-steps per CPU s | world-steps per wall s |")
    print("| --- | --- | --- |")
    for i, checkout in enumerate(checkouts):
        r = best[i]
        print(f"| {checkout} | {r['steps'] / r['cpu']:,.0f} | {r['steps'] / r['wall']:,.0f} |")


if __name__ == "__main__":
    main()
