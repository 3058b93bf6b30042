"""Steps per second of one gymnasium env, as a new RL user meets it: mjarl's single highway env beside
gymnasium's own MuJoCo envs, measured in one run (issue 32, item 4).

Each env is made by `gym.make` (so with gymnasium's default wrappers) and stepped with random actions from
its action space, resetting on termination or truncation, as a user's loop does. Rounds are interleaved
(every env once per round, ~`--seconds` each) and each env's best round counts, so a neighbour's load on
a shared machine hits all envs alike. Ratios are to InvertedPendulum-v5 in the same run. `--vector N`
adds mjarl's native vector env of N worlds, reported per world-step.

    python benchmarks/gym_speed.py                 # 3 rounds of 3 s per env
    python benchmarks/gym_speed.py --vector 64     # and the native vector env of 64 worlds
    python benchmarks/gym_speed.py --smoke         # one short round: that it runs (CI)
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core per process, as every mjarl benchmark
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402

import mjarl  # noqa: E402, F401  (registers the mjarl ids)

MJARL_ID = "mjarl/highway-attack_17_30-v0"
REFERENCE = "InvertedPendulum-v5"
"""What the ratios are to: gymnasium's cheapest MuJoCo env, the bar issue 32 sets."""


def _envs(vector: int) -> dict[str, object]:
    """label -> a started env (reset once, seeded), and its random actions' generator."""
    made: dict[str, object] = {
        REFERENCE: gym.make(REFERENCE),
        "HalfCheetah-v5": gym.make("HalfCheetah-v5"),
        "mjarl idm": gym.make(MJARL_ID, follower="idm"),
        "mjarl rl": gym.make(MJARL_ID, follower="rl"),
    }
    if vector:
        made[f"mjarl idm vector x{vector}"] = gym.make_vec(MJARL_ID, num_envs=vector,
                                                           vectorization_mode="vector_entry_point", follower="idm")
    for i, env in enumerate(made.values()):
        env.reset(seed=i)
        env.action_space.seed(i)
    return made


def _round(env, seconds: float, per_step: int) -> float:
    """Steps (world-steps for a vector env) per second of one timed stretch of a user's loop."""
    sample, step, reset = env.action_space.sample, env.step, env.reset
    vector = per_step > 1
    steps, start = 0, time.perf_counter()
    deadline = start + seconds
    while True:
        for _ in range(100):  # the clock is read once per 100 steps
            _, _, terminated, truncated, _ = step(sample())
            if not vector and (terminated or truncated):
                reset()
        steps += 100
        now = time.perf_counter()
        if now >= deadline:
            return steps * per_step / (now - start)


def measure(seconds: float, rounds: int, vector: int) -> dict[str, float]:
    """Best steps/s of each env over `rounds` interleaved rounds of `seconds` each."""
    envs = _envs(vector)
    best = dict.fromkeys(envs, 0.0)
    for _ in range(rounds):
        for label, env in envs.items():
            per_step = getattr(env, "num_envs", 1)
            best[label] = max(best[label], _round(env, seconds, per_step))
    for env in envs.values():
        env.close()
    return best


def report(best: dict[str, float]) -> str:
    """A table of steps/s and ratios to the reference."""
    ref = best[REFERENCE]
    lines = [f"{'env':<26} {'steps/s':>10} {'x ' + REFERENCE:>24}"]
    for label, rate in best.items():
        lines.append(f"{label:<26} {rate:>10,.0f} {rate / ref:>24.2f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=3.0, help="length of one round of one env, s")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds; each env's best counts")
    parser.add_argument("--vector", type=int, default=0, help="also the native vector env of this many worlds")
    parser.add_argument("--smoke", action="store_true", help="one round of 0.05 s per env (CI: that it runs)")
    args = parser.parse_args(argv)
    if args.smoke:
        args.seconds, args.rounds, args.vector = 0.05, 1, 2
    print(report(measure(args.seconds, args.rounds, args.vector)))


if __name__ == "__main__":
    main()
