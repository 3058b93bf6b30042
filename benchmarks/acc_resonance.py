"""Why `acc_iso15622` in [17, 35] is a hard cell: its crash needs repeated brake-and-accelerate cycles,
timed to the second, that fill the whole 60 s episode.

    python benchmarks/acc_resonance.py [--friction 0.9 0.6] [--cycles 1 2 3]
    python benchmarks/acc_resonance.py --smoke     # three cycles at two timings, dry road (CI)

A constructed lead through `mjarl.testing.simulate` (no attack method): from 34 m/s and a 2 s headway it
cruises 4 s, then repeats a cycle of full braking (-6 m/s^2) for 3 s (to the range's floor of 17 m/s),
a hold of H s, full acceleration (+2 m/s^2) for 9 s (back to 35 m/s) and a hold of C s. For each number of
cycles the script sweeps H and C over whole seconds and prints the lowest min t_h of each (H, C), marking
collisions; then how many of the pairs crash. It is the shape of `strong`'s two crashes of this cell in
docs/power_a2c_ranges (three such cycles, the collision in the episode's last 2 s).
"""

from __future__ import annotations

import argparse

import numpy as np

from mjarl.testing.simulate import simulate

BRAKE_S, ACCEL_S, CRUISE_S = 3.0, 9.0, 4.0
START_SPEED_MPS = 34.0


def cycles_signal(hold_low_s: float, hold_high_s: float, cycles: int) -> list[list[float]]:
    """[t, a] rows: cruise, then `cycles` of brake / hold low / accelerate / hold high."""
    rows, t = [[0.0, 0.0]], CRUISE_S
    for _ in range(cycles):
        rows.append([t, -6.0])
        t += BRAKE_S
        if hold_low_s > 0:
            rows.append([t, 0.0])
            t += hold_low_s
        rows.append([t, 2.0])
        t += ACCEL_S
        if hold_high_s > 0:
            rows.append([t, 0.0])
            t += hold_high_s
    return rows


def lowest_headway(hold_low_s: float, hold_high_s: float, cycles: int, friction: float) -> tuple[float, bool]:
    trace = simulate(cycles_signal(hold_low_s, hold_high_s, cycles), friction=friction, follower="acc_iso15622",
                     duration_s=60.0, start_speed_mps=START_SPEED_MPS, start_gap_m=2.0 * START_SPEED_MPS,
                     lead_speed_mps=(17.0, 35.0))
    return float(np.min(trace["t_h"])), bool(np.any(trace["collision"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--friction", type=float, nargs="+", default=[0.9, 0.6])
    parser.add_argument("--cycles", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--holds-low", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6])
    parser.add_argument("--holds-high", type=int, nargs="+", default=[2, 3, 4, 5, 6, 7, 8])
    parser.add_argument("--smoke", action="store_true", help="three cycles, H 4 s and C 4 or 8 s, friction 0.9")
    args = parser.parse_args()
    if args.smoke:
        args.friction, args.cycles, args.holds_low, args.holds_high = [0.9], [3], [4], [4, 8]
    for friction in args.friction:
        for cycles in args.cycles:
            print(f"\nfriction {friction}, {cycles} cycle(s): lowest min t_h, s (X: collision); rows H, columns C")
            print("H \\ C | " + " | ".join(f"{c} s" for c in args.holds_high))
            crashes = 0
            for hold_low in args.holds_low:
                cells = []
                for hold_high in args.holds_high:
                    headway, collided = lowest_headway(hold_low, hold_high, cycles, friction)
                    crashes += collided
                    cells.append("X" if collided else f"{headway:.2f}")
                print(f"{hold_low} s | " + " | ".join(cells))
            print(f"collisions: {crashes} of {len(args.holds_low) * len(args.holds_high)} timings")


if __name__ == "__main__":
    main()
