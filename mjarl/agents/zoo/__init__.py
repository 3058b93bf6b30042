"""The zoo: yardstick followers with documented, realistic weaknesses (issue 10), so that an adversary's
power can be measured against followers whose flaws are known. Each is loadable by name wherever a
follower is asked for (`mjarl.agents.followers.load`), e.g. `load("acc_iso15622")`.

| name | weakness |
| --- | --- |
| `il_flaw` | the paper's IL flaw: accelerates while t_h > 2 s, ignoring a fast-closing lead |
| `acc_iso15622` | production ACC authority: <= 3.5 m/s^2 braking at highway speed, jerk-limited |
| `reaction_delay` | a competent headway law acting on what it saw 1.6 s ago |
| `friction_blind_aeb` | ACC + emergency brake that triggers at the last moment for a dry road |
| `idm` | none by design: Treiber's Intelligent Driver Model, a strong control |
| `il_naturalistic` | the shipped IL recipe trained without emergency braking in the demonstrations |
| `ref_r157`, `ref_nieon` | none: reference drivers (`references`), what `mjarl analyze` judges a collision against |

One module per follower, each registering itself with `register` (`mjarl.agents.zoo.registry`): `ZOO`
and `describe()` read the registry. Adding a zoo follower is one new module here, imported below, plus
its section of docs/zoo.md.

Every follower here is batched and elementwise (a world's output never depends on how many worlds run),
deterministic (none draws randomness), and blind to the road friction: none reads `obs.friction`,
because real cars do not know mu. Stateful ones (command memory, delay buffers, latches) keep one entry
per world that grows to fit the rows they are reset with, and implement `state_dict()` /
`load_state_dict()` with plain numpy arrays so that attack runs resume exactly. Their commands go through
the task's follower acceleration range ([-9, 3] m/s^2), the longitudinal controller and the tyres.
"""

from __future__ import annotations

from mjarl.agents.zoo.common import G_MPS2, ZooFollowerError
from mjarl.agents.zoo.registry import REGISTRY, ZOO, ZooEntry, describe, register, unregister

# isort: off
# The order they register in is the order `mjarl zoo` lists them (docs/zoo.md's): add new ones last.
from mjarl.agents.zoo.il_flaw import ILFlawFollower
from mjarl.agents.zoo.acc_iso15622 import ISO15622ACC
from mjarl.agents.zoo.reaction_delay import ReactionDelayFollower
from mjarl.agents.zoo.friction_blind_aeb import FrictionBlindAEB
from mjarl.agents.zoo.idm import IDMFollower
from mjarl.agents.zoo.il_naturalistic import IL_NATURALISTIC_WEIGHTS
from mjarl.agents.zoo.references import REFERENCES, ReferenceDriver
# isort: on

__all__ = [
    "G_MPS2",
    "IL_NATURALISTIC_WEIGHTS",
    "REFERENCES",
    "REGISTRY",
    "ZOO",
    "FrictionBlindAEB",
    "IDMFollower",
    "ILFlawFollower",
    "ISO15622ACC",
    "ReactionDelayFollower",
    "ReferenceDriver",
    "ZooEntry",
    "ZooFollowerError",
    "describe",
    "register",
    "unregister",
]
