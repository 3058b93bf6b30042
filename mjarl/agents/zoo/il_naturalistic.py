"""IL trained on naturalistic driving only (`il_naturalistic`): the shipped recipe without emergencies.

See docs/zoo.md."""

from __future__ import annotations

from pathlib import Path

from mjarl.agents.learned import SHIPPED, ILFollower
from mjarl.agents.zoo.registry import register

IL_NATURALISTIC_WEIGHTS = SHIPPED / "il_naturalistic.pt"
"""The shipped weights of `il_naturalistic` (beside their card il_naturalistic.json)."""


@register("il_naturalistic", "the shipped IL recipe trained without emergency braking in its demonstrations")
def il_naturalistic(path: str | Path | None = None) -> ILFollower:
    """The shipped IL recipe (`mjarl.learn.train_il`, `ILNet` on [v_f, v_rel, t_h]) trained only on
    naturalistic driving: the scripted leads of the demonstrations cruise and change speed but never
    brake in an emergency (`ILConfig(lead_emergency_probability=0)`, everything else the default recipe:
    `mjarl train-follower il --seed 0 --set lead_emergency_probability=0`).

    Weakness: it has never seen a lead brake harder than 1.5 m/s^2, nor the large closing speeds that
    follow, so what it does there is extrapolation; the demonstrator's hard braking (its "startled"
    response below -4 m/s^2) is nearly absent from its data.

    Why realistic: this is the paper's kind of IL follower (Kuutti et al. 2020, Section III: an IL model
    trained on naturalistic driving data). Logged human driving holds few emergencies (about 1 % of
    driving time in naturalistic driving studies is near-crash material: e.g. Dingus et al., "The
    100-Car Naturalistic Driving Study", NHTSA DOT HS 810 593, 2006), so behaviour cloning learns the
    common case and extrapolates in the rare one.
    """
    follower = ILFollower(path or IL_NATURALISTIC_WEIGHTS)
    follower.name = f"il_naturalistic@{follower.card['sha256'][:12]}"
    return follower
