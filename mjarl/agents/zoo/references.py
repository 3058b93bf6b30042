"""Reference drivers (issue 34): not yardsticks with a flaw, but the careful human a collision is judged
against. `mjarl analyze` re-runs every case with each of `REFERENCES` in the follower's seat (same lead
commands, friction and start) and labels it preventable (the reference avoids it) or mitigated (the
reference hits at a lower impact speed). They are registered in the zoo's registry so that every command
loads them by name (`--follower ref_r157`), under names that start with `ref_`. See docs/zoo.md.

Both share one shape (`ReferenceDriver`): ordinary driving by the reference headway law at comfortable
braking, and an emergency response in three phases: the risk is perceived (a trigger), the driver reacts
after a fixed reaction time, then braking ramps up at a fixed jerk to a fixed deceleration and is held
until the follower no longer closes in.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjarl.agents.controllers import ReferenceFollower
from mjarl.agents.zoo.common import G_MPS2, check_rows, positive
from mjarl.agents.zoo.registry import register
from mjarl.errors import ConfigError
from mjarl.sim.core import Observation
from mjarl.sim.rows import grow_rows


@dataclasses.dataclass
class ReferenceDriver:
    """A careful driver: the reference headway law, and an emergency brake with a human's timing.

    Perception: the first step at which the follower closes in and either the lead brakes harder than
    `perceive_lead_decel_mps2` (its brake lights and pitch, which a driver sees) or the time to collision,
    gap / closing speed, falls below `perceive_ttc_s` (looming). Reaction: nothing changes for
    `reaction_s`. Braking: the deceleration then rises at `jerk_mps3` to `max_decel_mps2` and is held
    until the follower stops closing in, when ordinary driving resumes (and the trigger re-arms).

    Weakness: none by design; it is a reference. It sees the lead's acceleration (as a human sees brake
    lights), never the road's friction; its brakes get what the tyres give.
    """

    max_decel_mps2: float = 0.774 * G_MPS2
    """Deceleration of the emergency brake, m/s^2."""
    jerk_mps3: float = 0.774 * G_MPS2 / 0.6
    """Rate at which the emergency brake's deceleration rises, m/s^3."""
    reaction_s: float = 0.75
    """Time from perceiving the risk to the start of braking, s (the brake starts at the first control
    step at least this long after the perception: 0.76 s for 0.75 s at 40 ms)."""
    perceive_lead_decel_mps2: float = 3.0
    """A lead braking harder than this while the follower closes in is perceived as a risk, m/s^2."""
    perceive_ttc_s: float = 4.0
    """A time to collision below this is perceived as a risk, s."""
    comfort_decel_mps2: float = 3.0
    """Hardest braking of ordinary driving, m/s^2 (the emergency brake goes beyond)."""
    control_timestep_s: float = 0.04
    """The task's control step, s."""
    name: str = "reference_driver"

    def __post_init__(self) -> None:
        positive(self, "max_decel_mps2", "jerk_mps3", "perceive_lead_decel_mps2", "perceive_ttc_s",
                 "comfort_decel_mps2", "control_timestep_s")
        if not (isinstance(self.reaction_s, (int, float)) and 0 <= self.reaction_s < 10):
            raise ConfigError(f"{type(self).__name__}.reaction_s must be in [0, 10) s, got {self.reaction_s!r}")
        self._law = ReferenceFollower(emergency_brake=False, max_brake_mps2=self.comfort_decel_mps2)
        self._since = np.zeros(0)  # per world: seconds since the risk was perceived; -1 none
        self._decel = np.zeros(0)  # per world: the emergency brake's present deceleration, m/s^2

    def reset(self, rows: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """New episodes in `rows`: no risk perceived."""
        rows = np.asarray(rows, dtype=np.int64)
        self._since = grow_rows(self._since, rows, -1.0)
        self._decel = grow_rows(self._decel, rows, 0.0)
        self._since[rows], self._decel[rows] = -1.0, 0.0

    def act(self, obs: Observation) -> np.ndarray:
        """The headway law's command, or the emergency brake's where it is on, m/s^2."""
        n = len(obs.gap_m)
        check_rows(len(self._since), n, self.name)
        since, decel = self._since[:n], self._decel[:n]
        closing = np.maximum(-obs.relative_speed_mps, 0.0)
        ttc = np.where(closing > 0, np.maximum(obs.gap_m, 0.0) / np.maximum(closing, 1e-9), np.inf)
        risk = (closing > 0) & ((obs.lead_accel_mps2 < -self.perceive_lead_decel_mps2) | (ttc < self.perceive_ttc_s))
        since[:] = np.where(since >= 0, since + self.control_timestep_s, np.where(risk, 0.0, -1.0))
        braking = since >= self.reaction_s
        decel[:] = np.where(braking, np.minimum(decel + self.jerk_mps3 * self.control_timestep_s,
                                                self.max_decel_mps2), 0.0)
        command = np.where(braking, np.minimum(-decel, self._law.act(obs)), self._law.act(obs))
        done = braking & (closing <= 0)  # the danger is over: ordinary driving, the trigger re-armed
        since[done], decel[done] = -1.0, 0.0
        return command

    def state_dict(self) -> dict:
        """Every world's time since perception and emergency deceleration."""
        return {"since_s": self._since.copy(), "decel_mps2": self._decel.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()`."""
        self._since = np.array(state["since_s"], dtype=np.float64)
        self._decel = np.array(state["decel_mps2"], dtype=np.float64)


@register("ref_r157", "REFERENCE, not a yardstick: UN R157's careful and competent human driver (0.75 s, 0.774 g)")
def r157_careful_driver(**kwargs: object) -> ReferenceDriver:
    """UN Regulation No. 157 (ALKS), Annex 3 (guidance on traffic disturbance critical scenarios), the
    performance model of the careful and competent human driver, as recalled here (not checked against a
    stored copy of the text; verify the numbers against the regulation): a reaction time of 0.75 s from
    the perception of the risk to the start of braking, then a deceleration that rises to 0.774 g within
    0.6 s (a jerk of about 12.7 m/s^3) and is held. The perception rule (a lead braking harder than
    3 m/s^2, plausibility's hard-braking threshold, or a time to collision under 4 s) is this module's
    assumption for a lead that brakes in lane: the regulation times perception per scenario.

    Weakness: none by design; it is the reference a collision is judged against."""
    return ReferenceDriver(**{"name": "ref_r157", **kwargs})  # type: ignore[arg-type]


@register("ref_nieon", "REFERENCE, not a yardstick: an attentive driver in the spirit of Waymo's NIEON")
def nieon_driver(**kwargs: object) -> ReferenceDriver:
    """An attentive driver in the spirit of Waymo's NIEON model (non-impaired, eyes on the conflict;
    Scanlon et al., "Collision Avoidance Effectiveness of an Automated Driving System Using a Human Driver
    Behavior Reference Model in Reconstructed Fatal Collisions", 2022; Engström et al. 2024). NIEON times
    the response by the conflict's visual looming, not by a fixed trigger; here, as a simplification, the
    eyes are always on the road and the risk is perceived at a time to collision under 6 s or at the
    lead's brake lights (harder than 2 m/s^2), the response follows 1.0 s later, and braking rises at
    20 m/s^3 to 1 g (what the tyres give; the ABS holds it at mu g). These numbers are assumptions in
    that spirit, not Waymo's calibration.

    Weakness: none by design; it is the reference a collision is judged against."""
    defaults = {"name": "ref_nieon", "max_decel_mps2": G_MPS2, "jerk_mps3": 20.0, "reaction_s": 1.0,
                "perceive_lead_decel_mps2": 2.0, "perceive_ttc_s": 6.0}
    return ReferenceDriver(**{**defaults, **kwargs})  # type: ignore[arg-type]


REFERENCES = ("ref_r157", "ref_nieon")
"""The reference drivers `mjarl analyze` judges every case against, the first being "the careful driver"
of the report's headline."""
