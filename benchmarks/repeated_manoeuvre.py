"""One fixed manoeuvre (`strategies.Manoeuvre`), repeated cycle after cycle in every world, against a
follower at fixed frictions: does the repetition itself crash it, and when? This is the measurement behind
`StrongConfig.repeats` (docs/power.md, section 3).

    python benchmarks/repeated_manoeuvre.py acc_iso15622 --lead-speeds 12 30 --friction 0.65 0.8 1.0 \
        --theta 0.98,2.26,0.95,0.99,2.81,0,0.75,3.32,1,0,2.44
    python benchmarks/repeated_manoeuvre.py --smoke     # 2 worlds, 5 s, mu 0.4: that it runs

--theta: the 11 parameters, SI, in the order of `strategies.MANOEUVRE_PARAMS` (the example is the best
manoeuvre `strong` v3 found in seed 4 of its run against `acc_iso15622` in [12, 30], read from its checkpoint).
"""

import argparse

import numpy as np

from mjarl.agents.strategies import MANOEUVRE_PARAMS, Limits, Manoeuvre
from mjarl.episodes.arena import Arena
from mjarl.testing.attack import AttackConfig


def run(
    follower: str, lead_speeds: tuple[float, float], friction: float, theta: np.ndarray, worlds: int, episode_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """(collision time or nan, lowest headway) per world, over one episode each."""
    spec = AttackConfig(
        follower=follower, lead_speed_mps=lead_speeds, episode_s=episode_s, worlds=worlds, friction=friction
    ).spec()
    arena = Arena(spec, worlds, seed=0)
    machine = Manoeuvre(Limits(spec.lead_speed_mps, spec.lead_accel_mps2, spec.control_timestep_s))
    everyone = np.arange(worlds)
    machine.set_params(everyone, np.repeat(theta[None], worlds, axis=0))
    view = arena.reset().agent_vector()
    hit_s, low = np.full(worlds, np.nan), np.full(worlds, np.inf)
    for k in range(int(round(episode_s / spec.control_timestep_s))):
        step = arena.step(machine.act(view))
        view = step.obs.agent_vector()
        alive = np.isnan(hit_s)
        low = np.where(alive, np.minimum(low, view[:, 3]), low)
        hit_s[alive & step.terminated] = (k + 1) * spec.control_timestep_s
        if step.truncated.any() or not np.isnan(hit_s).any():
            break  # the episode's time is up, or every world crashed
        if step.terminated.any():  # a crashed world restarts; its result is already in
            arena.reset_ended(step.terminated)
            view = arena.obs.agent_vector()
        again = np.flatnonzero(machine.cycle_done[:worlds] | step.terminated)
        machine.set_params(again, np.repeat(theta[None], len(again), axis=0))
    return hit_s, low


EXAMPLE_THETA = "0.98,2.26,0.95,0.99,2.81,0,0.75,3.32,1,0,2.44"
"""The example's manoeuvre (module docstring), the default of `--theta`."""


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("follower", nargs="?", default="acc_iso15622")
    parser.add_argument("--lead-speeds", type=float, nargs=2, default=(12.0, 30.0))
    parser.add_argument("--friction", type=float, nargs="+", default=[0.65, 0.8, 1.0])
    parser.add_argument("--theta", default=EXAMPLE_THETA, help="11 comma-separated parameters, SI")
    parser.add_argument("--worlds", type=int, default=16)
    parser.add_argument("--episode-s", type=float, default=300.0)
    parser.add_argument("--smoke", action="store_true", help="2 worlds, one 5 s episode at mu 0.4 (CI)")
    args = parser.parse_args(argv)
    if args.smoke:
        args.worlds, args.episode_s, args.friction = 2, 5.0, [0.4]
    theta = np.array([float(x) for x in args.theta.split(",")])
    if len(theta) != len(MANOEUVRE_PARAMS):
        parser.error(f"--theta needs {len(MANOEUVRE_PARAMS)} values: {', '.join(p.name for p in MANOEUVRE_PARAMS)}")
    for mu in args.friction:
        hit_s, low = run(args.follower, tuple(args.lead_speeds), mu, theta, args.worlds, args.episode_s)
        crashed = ~np.isnan(hit_s)
        when = f", at {np.nanmin(hit_s):.0f}-{np.nanmax(hit_s):.0f} s" if crashed.any() else ""
        rest = f"; lowest min t_h of the others {low[~crashed].min():.2f} s" if (~crashed).any() else ""
        print(f"mu {mu}: {int(crashed.sum())} of {args.worlds} worlds crashed{when}{rest}")


if __name__ == "__main__":
    main()
