"""The reference values of docs/plausibility.md: the lead model's log-likelihood per second
(`mjarl.testing.plausibility`) of a few hand-made command sequences, of the model's own draws, and of the
zoo's committed crash cases, at the 40 ms control step.

    python benchmarks/plausibility_reference.py            # the page's table, as markdown
    python benchmarks/plausibility_reference.py --smoke    # 2 draws of 10 s: that it runs
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mjarl.testing.analysis import lead_plausibility
from mjarl.testing.cases import Case
from mjarl.testing.plausibility import plausibility, sample_lead

ROOT = Path(__file__).resolve().parents[1]
DT_S = 0.04


def per_s(accel_mps2: np.ndarray) -> float:
    """Log-likelihood per second of a command sequence at `DT_S`."""
    return plausibility(np.asarray(accel_mps2, dtype=float), DT_S)["log_likelihood_per_s"]


def sequences() -> list[tuple[str, np.ndarray]]:
    """The hand-made sequences, 10 s each."""
    steps = int(round(10.0 / DT_S))
    rows = [("cruising at 0 for 10 s", np.zeros(steps))]
    for k, brake in enumerate((-2.0, -3.0, -4.5, -6.0)):
        a = np.zeros(steps)
        a[int(round(3.5 / DT_S)) : int(round(6.5 / DT_S))] = brake  # a 3 s brake in the middle
        label = f"the same at {brake:g} m/s^2"
        if k == 0:
            label = f"cruising, a 3 s brake at {brake:g} m/s^2, cruising (10 s)"
        rows.append((label, a))
    second = int(round(1.0 / DT_S))
    rows.append(("alternating -6 and +2 m/s^2 every second (10 s)",
                 np.where((np.arange(steps) // second) % 2 == 0, -6.0, 2.0)))
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=40, help="seeds of the model's own draws")
    parser.add_argument("--draw-seconds", type=float, default=300.0)
    parser.add_argument("--cases", type=Path, default=ROOT / "tests" / "data" / "zoo_cases")
    parser.add_argument("--smoke", action="store_true", help="2 draws of 10 s (CI)")
    args = parser.parse_args(argv)
    if args.smoke:
        args.draws, args.draw_seconds = 2, 10.0
    lines = ["| lead commands | log-likelihood per s |", "| --- | --- |"]
    lines += [f"| {label} | {per_s(a):.1f} |" for label, a in sequences()]
    steps = int(round(args.draw_seconds / DT_S))
    draws = np.array([per_s(sample_lead(steps, DT_S, np.random.default_rng(s))) for s in range(args.draws)])
    lines.append(f"| the model's own draws, {args.draw_seconds:g} s ({args.draws} seeds) | {draws.mean():.1f} +- "
                 f"{1.96 * draws.std():.1f} (mean +- 1.96 sd over seeds) |")
    print("\n".join(lines))
    cases = {p.stem: lead_plausibility(Case.load(p))["log_likelihood_per_s"] for p in sorted(args.cases.glob("*.json"))}
    if cases:
        print()
        print("committed cases, log-likelihood per s:", ", ".join(f"{k} {v:.1f}" for k, v in cases.items()))


if __name__ == "__main__":
    main()
