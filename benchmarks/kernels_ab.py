"""The compiled kernels of issue 32 against the numpy definitions they replace, in one process, on the
shapes of `mjarl bench --grid` (16 learners of 16 worlds; the `rl` follower over 256 worlds): per call,
the CPU time (`time.process_time`, so that other jobs on a shared machine inflate it less than wall time)
of the paper A2C's rollout step, its update (forward, backward over 20 steps) and the follower's inference,
with `mjarl.nn.exact`'s functions as compiled now and as numpy computed them (tests/exact_numpy.py),
interleaved round by round. Both give the same bytes (checked here too).

    PYTHONPATH=. python benchmarks/kernels_ab.py [--rounds 5] [--seconds 1] [--smoke]

(PYTHONPATH=.: a script's own folder comes first on sys.path, so without it an editable install of
another checkout would be measured.)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import exact_numpy  # noqa: E402

from mjarl.nn import exact, inference, nets, stacked  # noqa: E402

NAMES = ("exp", "expm1", "log", "log1p", "tanh", "sigmoid", "softplus", "lstm_gates", "linear", "matmul_in",
         "matmul_weight", "rows_sum")
COMPILED = {name: getattr(exact, name) for name in NAMES}


def use(backend: str) -> None:
    """Point `mjarl.nn.exact`'s functions at the compiled kernels or at the numpy definitions."""
    for name in NAMES:
        setattr(exact, name, COMPILED[name] if backend == "compiled" else getattr(exact_numpy, name))
    inference._linear = exact.linear  # bound at import there


def workloads(learners: int = 16, worlds: int = 16, steps: int = 20) -> dict:
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    actor = stacked.from_modules([nets.Actor() for _ in range(learners)])
    critic = stacked.from_modules([nets.Critic() for _ in range(learners)])
    obs = rng.normal(size=(1, learners, worlds, 4))
    seq = rng.normal(size=(steps, learners, worlds, 4))
    state = (np.zeros((learners, worlds, 16)), np.zeros((learners, worlds, 16)))
    follower = inference.ActorInference(nets.Actor())
    raw = np.abs(rng.normal(size=(learners * worlds, 4))) * [20.0, 1.0, 3.0, 2.0]

    def rollout_step():
        mu, var, new_state, _ = stacked.Actor.forward(actor, obs, state)
        value = stacked.Critic.forward(critic, obs[0])[0]
        return mu, var, new_state[0], value

    def update():
        mu, var, _, cache = stacked.Actor.forward(actor, seq, state)
        grads = stacked.Actor.backward(actor, cache, mu * 0.1, var * 0.01)
        values, ccache = stacked.Critic.forward(critic, seq.transpose(1, 0, 2, 3).reshape(learners, -1, 4))
        grads.update({f"critic.{k}": v for k, v in stacked.Critic.backward(critic, ccache, values * 0.01).items()})
        return [grads[k] for k in sorted(grads)]

    def follow():
        mu, (h, _) = follower(raw, follower.initial_state(learners * worlds))
        return mu, h

    return {f"paper A2C rollout step (actor + critic, {learners} learners x {worlds} worlds)": rollout_step,
            f"paper A2C update ({steps} steps, forward + backward)": update,
            f"rl follower inference ({learners * worlds} worlds)": follow}


def same(a, b) -> bool:
    return all(np.asarray(x).tobytes() == np.asarray(y).tobytes() for x, y in zip(a, b, strict=True))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=1.0, help="CPU seconds per workload, backend and round")
    parser.add_argument("--smoke", action="store_true", help="2 learners of 4 worlds, 2 steps, one short round")
    args = parser.parse_args()
    if args.smoke:
        args.rounds, args.seconds = 1, 0.05
    work = workloads(2, 4, 2) if args.smoke else workloads()
    for name, fn in work.items():
        use("compiled")
        ours = fn()
        use("numpy")
        theirs = fn()
        assert same(ours, theirs), f"{name}: the compiled kernels and numpy differ"
    cpu = {(name, b): [] for name in work for b in ("numpy", "compiled")}
    for _ in range(args.rounds):
        for name, fn in work.items():
            for backend in ("numpy", "compiled"):
                use(backend)
                calls, start = 0, time.process_time()
                while time.process_time() - start < args.seconds:
                    fn()
                    calls += 1
                cpu[(name, backend)].append((time.process_time() - start) / calls)
    use("compiled")
    print("| workload | numpy, ms CPU a call | compiled, ms CPU a call | speed-up |")
    print("| --- | --- | --- | --- |")
    for name in work:
        old, new = min(cpu[(name, "numpy")]) * 1e3, min(cpu[(name, "compiled")]) * 1e3
        print(f"| {name} | {old:.2f} | {new:.2f} | {old / new:.2f}x |")
    print(f"(best of {args.rounds} interleaved rounds of {args.seconds} CPU s each; same bytes checked)")


if __name__ == "__main__":
    main()
