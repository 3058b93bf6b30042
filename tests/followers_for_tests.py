"""Followers used by the attack tests through `module:factory` (tests/ is put on sys.path)."""

import numpy as np


class Coaster:
    """Never brakes or accelerates: any slowing lead is hit."""

    name = "coaster"

    def reset(self, rows, rngs):
        pass

    def act(self, obs):
        return np.zeros(len(obs.gap_m))


def coaster():
    return Coaster()
