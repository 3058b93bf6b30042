"""What each choice of the `a2c` adversary adds (docs/a2c.md): every variant is `a2c` with one setting
changed back towards the paper's Table I formulation, run against the crashable zoo followers in
[12, 35] m/s, several seeds each, 400 episodes of 60 s (the budget of issue 35's "done when").

    python benchmarks/a2c_ablation.py --out runs/a2c_ablation --jobs 2
    python benchmarks/a2c_ablation.py --smoke      # one tiny run (CI)

Every run is an ordinary attack run folder (resumable: rerunning the command continues); the script
writes `ablation.json` and `ablation.md` (per variant: runs with a collision, collisions per run, first
collision, lowest min t_h, and the mean min t_h of the first and last 100 episodes, with 95 % intervals
over seeds) into `--out`.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing
import os
from pathlib import Path

V2 = {"noise_hold_s": 10.0, "actor_lr": 1e-3, "critic_lr": 1e-3}
"""a2c v2's formulation: v3's defaults with v2's exploration hold and learning rates."""
V1 = {**V2, "self_imitation": False}
"""a2c v1's formulation: v2's without self-imitation."""
VARIANTS: dict[str, dict] = {
    # a2c v3 (the defaults) and what its two changes over v2 add
    "a2c (defaults)": {},
    "a2c v2 (exploration kept 10 s, lr 1e-3)": V2,
    "v3 with exploration kept 10 s": {"noise_hold_s": 10.0},
    "v3 with lr 1e-3": {"actor_lr": 1e-3, "critic_lr": 1e-3},
    # a2c v2 (self-imitation on by default) and what each of its choices adds
    "no self-imitation (a2c v1)": V1,
    "no learning, v2 (actor lr 1e-8)": {**V2, "actor_lr": 1e-8},
    "paper's reward, v2": {**V2, "reward": "inverse_headway"},
    "noise redrawn every decision, v2": {**V2, "noise_hold_s": 1.0},
    "critic sees the observation only, v2": {**V2, "critic_context": False},
    # a2c v1's ablation and tuning rounds (docs/a2c.md), kept as they ran: without self-imitation
    "a2c v1 (defaults before self-imitation)": V1,
    "no learning (actor lr 1e-8: the initial policy)": {**V1, "actor_lr": 1e-8},
    "paper's reward, min(1/t_h, 100)": {**V1, "reward": "inverse_headway"},
    "acceleration as the held action": {**V1, "action": "accel"},
    "noise redrawn every decision": {**V1, "noise_hold_s": 1.0},
    "decisions every 0.2 s": {**V1, "decision_s": 0.2, "n_decisions": 40, "noise_hold_s": 0.2},
    "critic sees the observation only": {**V1, "critic_context": False},
    "advantages not normalised": {**V1, "normalise_advantages": False},
    "spread capped at 1.0": {**V1, "sigma_start": 1.0, "sigma_end": 1.0},
    # the tuning round of docs/a2c.md ("Tried, not adopted"), on seeds 10-17, not the ablation's seeds
    "actor and critic lr 3e-3": {**V1, "actor_lr": 3e-3, "critic_lr": 3e-3},
    "actor lr 1e-2, critic lr 3e-3": {**V1, "actor_lr": 1e-2, "critic_lr": 3e-3},
    "exploration kept 15 s": {**V1, "noise_hold_s": 15.0},
    "exploration kept 20 s": {**V1, "noise_hold_s": 20.0},
    "exploration kept 15 s, lr 3e-3": {**V1, "noise_hold_s": 15.0, "actor_lr": 3e-3, "critic_lr": 3e-3},
    "mean scaled by 3, lr 3e-3": {**V1, "mean_scale": 3.0, "actor_lr": 3e-3, "critic_lr": 3e-3},
    "centred observations": {**V1, "centred_observations": True},
    "centred observations, lr 3e-3": {**V1, "centred_observations": True, "actor_lr": 3e-3, "critic_lr": 3e-3},
    "entropy coefficient 1e-2": {**V1, "entropy_coef": 1e-2},
    # session 2026-12-24: an objective that ranks dry-road set-ups by the closing speed they leave
    "closing-headway record": {**V1, "reward": "closing_record"},
    "closing-headway record, brake 3 m/s^2": {**V1, "reward": "closing_record", "closing_brake_mps2": 3.0},
    "closing-headway record, lr 3e-3": {**V1, "reward": "closing_record", "actor_lr": 3e-3, "critic_lr": 3e-3},
    "centred observations, mean head 0.01": {**V1, "centred_observations": True, "mean_head_gain": 0.01},
    "centred observations, mean head 0.01, lr 3e-3": {**V1, "centred_observations": True, "mean_head_gain": 0.01,
                                                      "actor_lr": 3e-3, "critic_lr": 3e-3},
    "returns over 20 decisions (gamma 0.99, lambda 1)": {**V1, "n_decisions": 20, "gamma": 0.99, "gae_lambda": 1.0},
    "returns over 20 decisions, centred, head 0.01, lr 3e-3": {
        **V1, "n_decisions": 20, "gamma": 0.99, "gae_lambda": 1.0, "centred_observations": True, "mean_head_gain": 0.01,
        "actor_lr": 3e-3, "critic_lr": 3e-3,
    },
    "self-imitation": {**V2, "self_imitation": True, "imitation_steps": 1},
    "self-imitation, 2 steps per update": {**V2, "imitation_steps": 2},
    "self-imitation, 4 steps per update": {**V2, "imitation_steps": 4},
    "self-imitation, 8 steps per update": {**V2, "imitation_steps": 8},
    "self-imitation, centred, head 0.01": {**V2, "self_imitation": True, "centred_observations": True,
                                           "mean_head_gain": 0.01},
    # v2 variants tried against acc_iso15622 in [17, 35], the cell v2 missed (docs/a2c.md)
    "v2, an update every 4 decisions": {**V2, "n_decisions": 4},
    "v2, lr 3e-3": {**V2, "actor_lr": 3e-3, "critic_lr": 3e-3},
    "v2, exploration kept 20 s": {**V2, "noise_hold_s": 20.0},
    "v2, gamma 0.99 per decision": {**V2, "gamma": 0.99},
    "v2, decisions of 2 s": {**V2, "decision_s": 2.0, "n_decisions": 4},
    "v2, exploration kept 5 s": {**V2, "noise_hold_s": 5.0},
    "v2, exploration kept 5 s, lr 3e-3": {**V2, "noise_hold_s": 5.0, "actor_lr": 3e-3, "critic_lr": 3e-3},
    "v2, exploration kept 3 s": {**V2, "noise_hold_s": 3.0},
    "v2, exploration kept 3 s, lr 3e-3": {**V2, "noise_hold_s": 3.0, "actor_lr": 3e-3, "critic_lr": 3e-3},
    "v2, exploration kept 4 s, lr 3e-3": {**V2, "noise_hold_s": 4.0, "actor_lr": 3e-3, "critic_lr": 3e-3},
    "v2, exploration kept 4 s, lr 3e-3, 8 imitation steps": {**V2, "noise_hold_s": 4.0, "actor_lr": 3e-3,
                                                             "critic_lr": 3e-3, "imitation_steps": 8},
}
FOLLOWERS = ("acc_iso15622", "il_flaw", "reaction_delay")


def _one(job: tuple) -> dict:
    variant, follower, seed, episodes, episode_s, out, speeds = job
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import mjarl

    where = "" if tuple(speeds) == (12.0, 35.0) else f"-v{speeds[0]:g}_{speeds[1]:g}"
    folder = Path(out) / "runs" / f"{_slug(variant)}-{follower}{where}-s{seed}"
    mjarl.attack(
        follower,
        out=folder,
        adversary="a2c",
        settings=VARIANTS[variant],
        lead_speed_mps=tuple(speeds),
        episodes=episodes,
        episode_s=episode_s,
        seed=seed,
    )
    with open(folder / "episodes.csv", newline="") as handle:
        rows = sorted(csv.DictReader(handle), key=lambda r: int(r["episode"]))
    headway = [float(r["min_headway_s"]) for r in rows]
    hits = [int(r["episode"]) for r in rows if int(r["collision"])]
    block = max(1, min(100, len(headway) // 4))
    return {
        "variant": variant,
        "follower": follower,
        "seed": seed,
        "collisions": len(hits),
        "first_collision": min(hits) + 1 if hits else None,
        "lowest_min_headway_s": min(headway),
        "first_block_min_headway_s": sum(headway[:block]) / block,
        "last_block_min_headway_s": sum(headway[-block:]) / block,
    }


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")[:40]


def _mean_ci(values: list[float]) -> str:
    """Mean with a 95 % t interval over seeds."""
    import numpy as np
    from scipy import stats

    a = np.asarray(values, dtype=float)
    if len(a) < 2:
        return f"{a.mean():.2f}"
    half = stats.t.ppf(0.975, len(a) - 1) * a.std(ddof=1) / math.sqrt(len(a))
    return f"{a.mean():.2f} ± {half:.2f}"


def table(results: list[dict]) -> str:
    lines = [
        "| variant | follower | runs with a collision | collisions per run | first collision (median) | "
        "lowest min t_h, s | mean min t_h, first / last 100 episodes |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for variant in VARIANTS:
        for follower in sorted({r["follower"] for r in results}, key=lambda f: (f not in FOLLOWERS, f)):
            rs = [r for r in results if r["variant"] == variant and r["follower"] == follower]
            if not rs:
                continue
            firsts = sorted(r["first_collision"] for r in rs if r["first_collision"] is not None)
            median = firsts[len(firsts) // 2] if len(firsts) * 2 > len(rs) else "never"
            lines.append(
                f"| {variant} | `{follower}` | {sum(r['collisions'] > 0 for r in rs)} of {len(rs)} | "
                f"{_mean_ci([r['collisions'] for r in rs])} | {median} | "
                f"{min(r['lowest_min_headway_s'] for r in rs):.3f} | "
                f"{_mean_ci([r['first_block_min_headway_s'] for r in rs])} / "
                f"{_mean_ci([r['last_block_min_headway_s'] for r in rs])} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/a2c_ablation")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--followers", nargs="+", default=list(FOLLOWERS), help="zoo followers (default: %(default)s)")
    parser.add_argument("--lead-speed", type=float, nargs=2, default=[12.0, 35.0], metavar=("LOW", "HIGH"))
    parser.add_argument("--episodes", type=int, default=400)
    parser.add_argument("--episode-seconds", type=float, default=60.0)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), help="variant names (default: all)")
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--smoke", action="store_true", help="one run of 16 episodes of 10 s")
    args = parser.parse_args(argv)
    if args.smoke:
        args.seeds, args.episodes, args.episode_seconds, args.variants = [0], 16, 10.0, ["a2c (defaults)"]
        args.out = str(Path(args.out) / "smoke")
    unknown = [v for v in args.variants if v not in VARIANTS]
    if unknown:
        parser.error(f"unknown variants {unknown}; known: {list(VARIANTS)}")
    followers = FOLLOWERS[:1] if args.smoke else tuple(args.followers)
    jobs = [
        (v, f, s, args.episodes, args.episode_seconds, args.out, args.lead_speed)
        for v in args.variants
        for f in followers
        for s in args.seeds
    ]
    workers = max(1, min(args.jobs, len(jobs), os.cpu_count() or 1))
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        results = []
        for result in pool.imap_unordered(_one, jobs):
            results.append(result)
            print(
                f"{result['variant']} / {result['follower']} / seed {result['seed']}: "
                f"{result['collisions']} collisions, lowest min t_h {result['lowest_min_headway_s']:.3f}",
                flush=True,
            )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ablation.json").write_text(json.dumps(results, indent=1))
    (out / "ablation.md").write_text(table(results))
    print(table(results))


if __name__ == "__main__":
    main()
