"""Do packed `paper` learners learn as learners alone do? The same seeds run twice, alone (one Batch each,
`AttackRun`) and packed (one Batch, stacked networks, `AttackPack`), and their learning curves are put side
by side: the return and the min headway per episode, in windows of episodes, each curve's mean and
spread over the seeds. Writes a markdown table and a PNG.

    python benchmarks/packing_curves.py --out runs/packing_curves [--seeds 0 1 2 3 4] [--episodes 320]
        [--physics abs_40ms|locking_5ms]

The folders resume: rerunning the command continues where it stopped.
"""

import argparse
import csv
from pathlib import Path

import numpy as np

from mjarl.sim.spec import DEFAULT_PHYSICS, PHYSICS
from mjarl.testing.attack import AttackConfig, AttackRun
from mjarl.testing.packing import AttackPack


def curves(folders, episodes, window):
    """(seeds, windows) arrays of the mean return and the mean min headway per window of episodes."""
    returns, headways = [], []
    for folder in folders:
        with open(Path(folder) / "episodes.csv", newline="") as f:
            rows = sorted(csv.DictReader(f), key=lambda r: int(r["episode"]))[:episodes]
        r = np.array([float(row["return"]) for row in rows]).reshape(-1, window).mean(axis=1)
        h = np.array([float(row["min_headway_s"]) for row in rows]).reshape(-1, window).mean(axis=1)
        returns.append(r)
        headways.append(h)
    return np.array(returns), np.array(headways)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/packing_curves"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--episodes", type=int, default=320)
    parser.add_argument("--episode-seconds", type=float, default=60.0)
    parser.add_argument("--window", type=int, default=32)
    parser.add_argument("--follower", default="il")
    parser.add_argument("--lead-speeds", type=float, nargs=2, default=[12.0, 35.0])
    parser.add_argument("--physics", choices=list(PHYSICS), default=DEFAULT_PHYSICS)
    parser.add_argument("--worlds", type=int, default=AttackConfig.worlds, help="worlds per run")
    parser.add_argument("--smoke", action="store_true", help="2 seeds x 2 episodes of 2 s against weak (CI)")
    args = parser.parse_args(argv)
    if args.smoke:
        args.seeds, args.episodes, args.episode_seconds, args.window, args.worlds = [0, 1], 2, 2.0, 1, 2
        args.follower = "weak"
    configs = [AttackConfig(follower=args.follower, lead_speed_mps=tuple(args.lead_speeds), seed=s,
                            episodes=args.episodes, episode_s=args.episode_seconds, adversary="paper",
                            checkpoint_every=50, physics=args.physics, worlds=args.worlds) for s in args.seeds]
    alone = [args.out / "alone" / f"seed{s}" for s in args.seeds]
    packed = [args.out / "packed" / f"seed{s}" for s in args.seeds]
    for config, folder in zip(configs, alone, strict=True):
        AttackRun(config, folder).run()
    AttackPack(list(zip(configs, packed, strict=True))).run()

    window = args.window
    ra, ha = curves(alone, args.episodes, window)
    rp, hp = curves(packed, args.episodes, window)
    lines = [f"`paper` vs {args.follower} in {args.lead_speeds}, seeds {args.seeds}, {args.episodes} episodes of "
             f"{args.episode_seconds:g} s, windows of {window} episodes: mean (std over seeds)", "",
             "| episodes | return alone | return packed | min t_h alone (s) | min t_h packed (s) |",
             "| --- | --- | --- | --- | --- |"]
    for k in range(ra.shape[1]):
        lines.append(f"| {k * window}-{(k + 1) * window - 1} | {ra[:, k].mean():.1f} ({ra[:, k].std():.1f}) | "
                     f"{rp[:, k].mean():.1f} ({rp[:, k].std():.1f}) | {ha[:, k].mean():.3f} ({ha[:, k].std():.3f}) | "
                     f"{hp[:, k].mean():.3f} ({hp[:, k].std():.3f}) |")
    gap = np.abs(ra.mean(0) - rp.mean(0)) / np.maximum(np.sqrt((ra.var(0) + rp.var(0)) / len(args.seeds)), 1e-9)
    lines += ["", f"Largest gap between the mean return curves, in standard errors of the difference: {gap.max():.2f}"]
    text = "\n".join(lines)
    print(text)
    (args.out / "packing_curves.md").write_text(text + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = (np.arange(ra.shape[1]) + 0.5) * window
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, (a, p, label) in zip(axes, ((ra, rp, "return per episode"), (ha, hp, "min headway per episode (s)")),
                                 strict=True):
        for data, name, colour in ((a, "alone", "tab:blue"), (p, "packed", "tab:orange")):
            ax.plot(x, data.mean(0), color=colour, label=f"{name} (mean of {len(args.seeds)} seeds)")
            ax.fill_between(x, data.min(0), data.max(0), color=colour, alpha=0.2)
        ax.set_xlabel("episode")
        ax.set_ylabel(label)
        ax.legend()
    fig.suptitle(f"paper adversary vs {args.follower}, v_lead {args.lead_speeds}: alone and packed (band: min-max)")
    fig.tight_layout()
    fig.savefig(args.out / "packing_curves.png", dpi=110)


if __name__ == "__main__":
    main()
