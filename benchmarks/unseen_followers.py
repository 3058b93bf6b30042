"""Followers `strong` v4 was not tuned on (variants of zoo designs with other parameters), for checking an
attack method beyond the zoo (docs/power.md, section 4). As `module:factory` followers:

    PYTHONPATH=benchmarks mjarl power --preset full --methods strong \
        --followers unseen_followers:acc_damped unseen_followers:delay_1s --lead-speeds 12-35 \
        --seeds 0 1 2 3 4 --episodes 200 --jobs 2 --out runs/power_unseen

Run as a script, it loads each follower by its `module:factory` name, as the command above does, and lists
them (`--smoke` is the same: it is already the smallest mode).
"""

import argparse
import dataclasses
import sys
from pathlib import Path

from mjarl.agents.zoo import ISO15622ACC, ReactionDelayFollower


def acc_damped() -> ISO15622ACC:
    """A better damped ACC: speed gain 0.4 1/s (the zoo's: 0.07), a 1.5 s gap, 3.0 m/s^2 of authority."""
    return dataclasses.replace(
        ISO15622ACC(), headway_s=1.5, speed_gain_per_s=0.4, max_decel_high_mps2=3.0, name="acc_damped"
    )


def delay_1s() -> ReactionDelayFollower:
    """`reaction_delay` with a 1.0 s reaction time (the zoo's: 1.6 s)."""
    return dataclasses.replace(ReactionDelayFollower(), delay_s=1.0, name="delay_1s")


def acc_short_gap() -> ISO15622ACC:
    """The zoo's ACC at its shortest common time gap, 1.2 s (the zoo's: 2.0 s)."""
    return dataclasses.replace(ISO15622ACC(), headway_s=1.2, name="acc_short_gap")


def acc_4_5() -> ISO15622ACC:
    """The zoo's ACC with 4.5 m/s^2 of braking authority at highway speed (the zoo's: 3.5 m/s^2)."""
    return dataclasses.replace(ISO15622ACC(), max_decel_high_mps2=4.5, name="acc_4_5")


FACTORIES = (acc_damped, delay_1s, acc_short_gap, acc_4_5)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smoke", action="store_true", help="the same: load and list each follower (CI)")
    parser.parse_args(argv)
    from mjarl.agents import followers

    sys.path.insert(0, str(Path(__file__).resolve().parent))  # as PYTHONPATH=benchmarks does
    for factory in FACTORIES:
        name = f"unseen_followers:{factory.__name__}"
        followers.load(name)
        print(f"{name}: {(factory.__doc__ or '').strip()}")


if __name__ == "__main__":
    main()
