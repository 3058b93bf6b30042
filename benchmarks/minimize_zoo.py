"""The mildest crashing lead of every crashable zoo cell: each committed case of tests/data/zoo_cases_abs_40ms/
(one per crash cell, docs/zoo.md) minimized by each objective, the original and the minimized side by side
(peak deceleration, peak jerk, log-likelihood under the lead model), as a markdown table (docs/minimize.md).

    python benchmarks/minimize_zoo.py --budget 40 --out runs/zoo_minimized
    python benchmarks/minimize_zoo.py --smoke     # one case, one objective, 2 simulations: that it runs

Writes OUT/<case>.min-<objective>.json (+ .png) for each milder case found, OUT/results.json and
OUT/table.md; prints the table. Every minimized case is checked to replay bit for bit before it is written
(`mjarl.testing.minimize`)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from mjarl.testing import minimize
from mjarl.testing.cases import Case

ROOT = Path(__file__).resolve().parents[1]


def _shown(path: Path) -> str:
    """`path` relative to the repository where it lies inside it (what the docs and origins name)."""
    full = path.resolve()
    return str(full.relative_to(ROOT)) if full.is_relative_to(ROOT) else str(path)


def _fmt(fig: dict | None, key: str, digits: int) -> str:
    """A figure, or a dash where there is none."""
    if fig is None or fig.get(key) is None:
        return "-"
    return f"{fig[key]:.{digits}f}"


def main(argv: list[str] | None = None) -> None:
    """Minimize every case by every objective asked for; write the cases, results.json and table.md."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    corpus = ROOT / "tests" / "data" / "zoo_cases_abs_40ms"
    parser.add_argument("--cases", nargs="+", default=sorted(str(p) for p in corpus.glob("*.json")),
                        help="case files (default: the zoo's crash cells at abs_40ms)")
    parser.add_argument("--objectives", nargs="+", default=list(minimize.OBJECTIVES), choices=minimize.OBJECTIVES,
                        help="objectives to minimize by (default all)")
    parser.add_argument("--budget", type=int, default=minimize.DEFAULT_BUDGET,
                        help="simulations per case and objective")
    parser.add_argument("--out", default="runs/zoo_minimized", help="folder for the minimized cases")
    parser.add_argument("--smoke", action="store_true", help="one case, one objective, 2 simulations (CI)")
    args = parser.parse_args(argv)
    if args.smoke:
        args.cases, args.objectives, args.budget = args.cases[:1], args.objectives[:1], 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for path in args.cases:
        case = Case.load(Path(path))
        cell = Path(path).stem
        for objective in args.objectives:
            t0 = time.perf_counter()
            result = minimize.minimize(case, objective, args.budget, origin_path=_shown(Path(path)))
            wall = time.perf_counter() - t0
            written = None
            if result.case is not None:
                written = minimize.write(result, out / f"{cell}.min-{objective}.json")[0]
            best = result.best
            rows.append({"case": cell, "objective": objective, "simulations": result.simulations, "wall_s": wall,
                         "before": result.before, "after": result.after,
                         "family": best.family if best else None,
                         "decel_cap_mps2": best.decel_cap_mps2 if best else None,
                         "jerk_limit_mps3": best.jerk_limit_mps3 if best and best.jerk_limit_mps3 != float("inf")
                         else None,
                         "impact_speed_mps": result.case.impact_speed_mps if result.case else None,
                         "minimized": _shown(written) if written else None})
            print(f"{cell} {objective}: {result.summary().splitlines()[0]} ({wall:.1f} s)", flush=True)
    (out / "results.json").write_text(json.dumps(rows, indent=1))
    lines = ["| cell (case) | objective | peak decel, m/s^2 | peak jerk, m/s^3 | log-likelihood per s | "
             "log-likelihood | lead found | impact, m/s | simulations |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        b, a = r["before"], r["after"]
        def pair(key: str, digits: int, b: dict = b, a: dict | None = a) -> str:
            return f"{_fmt(b, key, digits)} -> {_fmt(a, key, digits)}" if a else f"{_fmt(b, key, digits)} (no milder)"
        found = "-" if not r["family"] else (f"{r['family']}, cap {r['decel_cap_mps2']:.2f}" + (
            f", jerk <= {r['jerk_limit_mps3']:.1f}" if r["jerk_limit_mps3"] else ""))
        lines.append(f"| `{r['case']}` | {r['objective']} | {pair('peak_decel_mps2', 2)} | "
                     f"{pair('peak_jerk_mps3', 1)} | "
                     f"{pair('log_likelihood_per_s', 2)} | {pair('log_likelihood', 0)} | {found} | "
                     f"{_fmt(r, 'impact_speed_mps', 2)} | {r['simulations']} |")
    table = "\n".join(lines) + "\n"
    (out / "table.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()
