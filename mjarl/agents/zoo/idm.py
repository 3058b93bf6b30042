"""The Intelligent Driver Model (`idm`): a strong control with published highway parameters. See docs/zoo.md."""

from __future__ import annotations

import dataclasses

import numpy as np

from mjarl.agents.zoo.common import positive
from mjarl.agents.zoo.registry import register
from mjarl.nn import exact
from mjarl.sim.core import Observation


@register("idm", "Treiber's Intelligent Driver Model, published highway parameters: a strong control")
@dataclasses.dataclass
class IDMFollower:
    """Treiber's Intelligent Driver Model, a strong control: no known weakness within the task's limits
    except what the tyres cannot give.

    a = a_max [1 - (v / v0)^delta - (s* / s)^2],  s* = s0 + max(0, v T + v dv / (2 sqrt(a_max b))),
    with s the bumper gap and dv = v - v_lead the approach rate. Parameters: the highway set of
    M. Treiber, A. Hennecke, D. Helbing, "Congested traffic states in empirical observations and
    microscopic simulations", Phys. Rev. E 62, 1805 (2000), Table I: v0 = 120 km/h, T = 1.6 s,
    a = 0.73 m/s^2, b = 1.67 m/s^2, delta = 4, s0 = 2 m. In steady state behind a lead at speed v the gap
    is s_e(v) = (s0 + v T) / sqrt(1 - (v / v0)^delta) (Treiber and Kesting, "Traffic Flow Dynamics",
    Springer 2013, Section 11.3). The braking term is unbounded, so in a real emergency it asks for as
    much as needed; the task's follower range (9 m/s^2) and the tyres cap it.

    Weakness: none designed in. Its desired speed v0 = 33.3 m/s is below the top of the [12, 35] and
    [17, 35] ranges, so it lets a faster lead go, which only makes it safer.
    """

    desired_speed_mps: float = 120.0 / 3.6
    """v0, m/s (120 km/h)."""
    time_headway_s: float = 1.6
    """T, s."""
    max_accel_mps2: float = 0.73
    """a, m/s^2."""
    comfortable_decel_mps2: float = 1.67
    """b, m/s^2."""
    exponent: float = 4.0
    """delta."""
    standstill_gap_m: float = 2.0
    """s0, m."""
    min_gap_m: float = 0.1
    """Smallest gap the interaction term divides by, m (keeps it finite once the cars touch)."""
    name: str = "idm"

    def __post_init__(self) -> None:
        positive(self, *(f.name for f in dataclasses.fields(self) if f.name != "name"))

    def equilibrium_gap_m(self, speed_mps: float | np.ndarray) -> np.ndarray:
        """s_e(v) = (s0 + v T) / sqrt(1 - (v / v0)^delta), m, for 0 <= v < v0."""
        v = np.asarray(speed_mps, dtype=np.float64)
        return (self.standstill_gap_m + v * self.time_headway_s) / np.sqrt(
            1.0 - exact.power(v / self.desired_speed_mps, self.exponent)
        )

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Stateless: nothing to reset."""

    def act(self, obs: Observation) -> np.ndarray:
        """Desired accelerations, m/s^2."""
        v = np.maximum(obs.follower_speed_mps, 0.0)
        approach = -obs.relative_speed_mps
        dynamic = v * self.time_headway_s + v * approach / (
            2.0 * np.sqrt(self.max_accel_mps2 * self.comfortable_decel_mps2)
        )
        desired_gap = self.standstill_gap_m + np.maximum(dynamic, 0.0)
        gap = np.maximum(obs.gap_m, self.min_gap_m)
        free = 1.0 - exact.power(v / self.desired_speed_mps, self.exponent)
        return self.max_accel_mps2 * (free - (desired_gap / gap) ** 2)
