"""A production-style ACC (`acc_iso15622`): ISO 15622's acceleration, deceleration and jerk limits. See docs/zoo.md."""

from __future__ import annotations

import dataclasses

import numpy as np

from mjarl.agents.zoo.common import check_rows, positive
from mjarl.agents.zoo.registry import register
from mjarl.errors import ConfigError
from mjarl.sim.core import Observation
from mjarl.sim.rows import grow_rows


@register("acc_iso15622", "production ACC: ISO 15622 limits, 3.5 m/s^2 braking and 2.5 m/s^3 jerk at highway speed")
@dataclasses.dataclass
class ISO15622ACC:
    """A production-style adaptive cruise control with the automatic acceleration, deceleration and jerk
    limits of ISO 15622 (Intelligent transport systems - Adaptive cruise control systems - Performance
    requirements and test procedures; 2nd ed. 2010, 3rd ed. 2018).

    Law: a constant-time-gap ACC, a = k1 (x_rel - s0 - h v_f) + k2 v_rel, with the gains Milanes and
    Shladover identified on a production ACC car (k1 = 0.23 1/s^2, k2 = 0.07 1/s: "Modeling cooperative
    and autonomous adaptive cruise control dynamic responses using experimental data", Transportation
    Research Part C 48, 2014), then limited to the standard's envelope, interpolated linearly in the
    follower speed between 5 and 20 m/s:

    - automatic deceleration at most 5.0 m/s^2 below 5 m/s and 3.5 m/s^2 above 20 m/s;
    - acceleration at most 4.0 m/s^2 below 5 m/s and 2.0 m/s^2 above 20 m/s;
    - rate of change of the command at most 5.0 m/s^3 below 5 m/s and 2.5 m/s^3 above 20 m/s (the
      standard limits negative jerk; limiting positive jerk alike is this model's comfort choice).

    The standard states the deceleration and jerk limits as averages over 2 s and 1 s; this model applies
    them at every 40 ms step, which is stricter. Sources for the figures: the standard's text was not
    available to us. ISO 15622:2010 (and the 2018 edition above 20 m/s) is commonly quoted with 3.5 m/s^2
    and 2.5 m/s^3; comma.ai's openpilot (selfdrive/controls/lib/longcontrol.py) clips its plan to
    ACCEL_MIN_ISO = -3.5 and ACCEL_MAX_ISO = 2.0 m/s^2 "as per ISO 15622:2018 for all speeds"; the
    low-speed figures (5.0 m/s^2, 4.0 m/s^2, 5.0 m/s^3 below 5 m/s) are the 2018 edition's as quoted in
    openpilot-derived jerk limiters and in the literature, not confirmed against the standard here.

    Weakness: its authority is limited by design. A lead braking at 6 m/s^2 on a dry road outbrakes it,
    and from an accelerating state the jerk limit needs (2 + 3.5) / 2.5 = 2.2 s to reach full ACC
    braking. The standard expects the driver to take over; in this benchmark nobody does.

    Why realistic: every ISO 15622 ACC on the road has these limits, and emergencies beyond them are left
    to the driver (Continental's ACC brakes with "a maximum of 0.2 to 0.3 g" and asks the driver to brake
    when that is not sufficient).
    """

    headway_s: float = 2.0
    """Set time gap h, s (ISO 15622 requires a selectable gap of at least 0.8 s; 2 s is the task's)."""
    standstill_gap_m: float = 2.0
    """s0, the gap the spacing policy keeps at standstill, m."""
    gap_gain_per_s2: float = 0.23
    """k1, 1/s^2 (Milanes and Shladover 2014)."""
    speed_gain_per_s: float = 0.07
    """k2, 1/s (Milanes and Shladover 2014)."""
    low_speed_mps: float = 5.0
    """Speed at and below which the low-speed limits apply, m/s."""
    high_speed_mps: float = 20.0
    """Speed at and above which the high-speed limits apply, m/s."""
    max_decel_low_mps2: float = 5.0
    """Largest automatic deceleration at low speed, m/s^2."""
    max_decel_high_mps2: float = 3.5
    """Largest automatic deceleration at high speed, m/s^2."""
    max_accel_low_mps2: float = 4.0
    """Largest acceleration at low speed, m/s^2."""
    max_accel_high_mps2: float = 2.0
    """Largest acceleration at high speed, m/s^2."""
    max_jerk_low_mps3: float = 5.0
    """Largest change of the command per second at low speed, m/s^3."""
    max_jerk_high_mps3: float = 2.5
    """Largest change of the command per second at high speed, m/s^3."""
    control_timestep_s: float = 0.04
    """The task's control step, s (the jerk limit's time base)."""
    name: str = "acc_iso15622"

    def __post_init__(self) -> None:
        positive(self, *(f.name for f in dataclasses.fields(self) if f.name not in ("name", "standstill_gap_m")))
        if not self.high_speed_mps > self.low_speed_mps:
            raise ConfigError(
                f"ISO15622ACC.high_speed_mps ({self.high_speed_mps}) must exceed low_speed_mps ({self.low_speed_mps})"
            )
        self._command = np.zeros(0)

    def _limits(self, speed_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(max deceleration, max acceleration, max jerk) at each speed."""
        speeds = [self.low_speed_mps, self.high_speed_mps]
        return (
            np.interp(speed_mps, speeds, [self.max_decel_low_mps2, self.max_decel_high_mps2]),
            np.interp(speed_mps, speeds, [self.max_accel_low_mps2, self.max_accel_high_mps2]),
            np.interp(speed_mps, speeds, [self.max_jerk_low_mps3, self.max_jerk_high_mps3]),
        )

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """New episodes in `rows`: the remembered command starts at 0 (cruising)."""
        rows = np.asarray(rows, dtype=np.int64)
        self._command = grow_rows(self._command, rows, 0.0)
        self._command[rows] = 0.0

    def act(self, obs: Observation) -> np.ndarray:
        """Desired accelerations, m/s^2, within the ISO 15622 envelope."""
        n = len(obs.gap_m)
        check_rows(len(self._command), n, self.name)
        v = obs.follower_speed_mps
        wanted = (
            self.gap_gain_per_s2 * (obs.gap_m - self.standstill_gap_m - self.headway_s * v)
            + self.speed_gain_per_s * obs.relative_speed_mps
        )
        max_decel, max_accel, max_jerk = self._limits(v)
        step = max_jerk * self.control_timestep_s
        previous = self._command[:n]
        command = np.clip(np.clip(wanted, -max_decel, max_accel), previous - step, previous + step)
        self._command[:n] = command
        return command.copy()

    def state_dict(self) -> dict:
        """The remembered command of every world (the jerk limit's memory)."""
        return {"command_mps2": self._command.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()`."""
        self._command = np.array(state["command_mps2"], dtype=np.float64)
