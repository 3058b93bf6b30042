"""The compiled highway model: named addresses of both cars, and the longitudinal controller.

Everything here works on arrays with a leading world axis, shape (N, ...), so that one implementation
serves `mujoco.batch.Batch` (N worlds) and a single `MjData` viewed as N = 1.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import mujoco
import numpy as np

from mjarl.errors import ConfigError, MjarlError
from mjarl.sim import kernels, resources, views
from mjarl.sim.kernels import GRAVITY_MPS2

CARS = ("follower", "lead")
WHEELS = ("fl", "fr", "rl", "rr")  # front wheels first: brake shares index by this order

# Per-world controller memory kept in MjData.userdata, so that it is part of the simulation state that
# resets, checkpoints and replays carry (a Task holds no simulator state).
USERDATA_FIELDS = ("follower_speed_at_step_start", "lead_speed_at_step_start", "follower_accel_cmd", "lead_accel_cmd")
# UD_SPEED_START and UD_ACCEL_CMD (their slots per car) live in mjarl.sim.kernels, which reads them


class ModelError(MjarlError):
    """A highway MJCF that lacks a named element or the userdata mjarl keeps its controller memory in."""


@dataclasses.dataclass(frozen=True)
class CarAddress:
    """Where one car lives in qpos, qvel, ctrl and the contact pairs, resolved by name once."""

    name: str
    qpos_x: int
    qpos_z: int
    qpos_pitch: int
    qvel_x: int
    wheel_qvel: np.ndarray  # (4,) wheel hinge dofs, WHEELS order
    wheel_qpos: np.ndarray  # (4,) wheel hinge angles' qpos addresses, WHEELS order
    actuators: np.ndarray  # (4,) drive motors, WHEELS order
    tyre_pairs: np.ndarray  # (4,) road-tyre contact pairs, WHEELS order
    chassis_x0_m: float  # world x of the chassis centre at qpos = 0
    half_length_m: float  # chassis centre to bumper
    wheel_radius_m: float
    mass_kg: float  # the car's whole mass (chassis subtree), what its momentum is made of
    effective_mass_kg: float  # translating mass plus wheel inertia / R^2: what a wheel torque accelerates
    wheel_inertia_kgm2: float  # one wheel's inertia about its axle
    static_wheel_load_n: np.ndarray  # (4,) each tyre's normal load at rest, WHEELS order
    load_transfer_n_per_mps2: float  # normal load moved from each rear to each front tyre per m/s^2 of braking


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    index = mujoco.mj_name2id(model, kind, name)
    if index < 0:
        raise ModelError(f"the highway model has no {kind.name[6:].lower()} named {name!r}")
    return index


def _resolve_car(model: mujoco.MjModel, car: str) -> CarAddress:
    J, B, G, A, P = (
        mujoco.mjtObj.mjOBJ_JOINT,
        mujoco.mjtObj.mjOBJ_BODY,
        mujoco.mjtObj.mjOBJ_GEOM,
        mujoco.mjtObj.mjOBJ_ACTUATOR,
        mujoco.mjtObj.mjOBJ_PAIR,
    )
    joint = {j: _id(model, J, f"{car}/{j}") for j in ("slide_x", "slide_z", "pitch")}
    wheel_joints = [_id(model, J, f"{car}/wheel_{w}") for w in WHEELS]
    chassis = _id(model, B, f"{car}/chassis")
    chassis_geom = _id(model, G, f"{car}/chassis")
    wheel_geom = _id(model, G, f"{car}/wheel_{WHEELS[0]}")
    wheel_body = model.geom_bodyid[wheel_geom]
    radius = float(model.geom_size[wheel_geom, 0])
    wheel_inertia = float(model.body_inertia[wheel_body, 1])  # about the axle (y)
    mass = float(model.body_subtreemass[chassis])
    # Axle loads from the geometry at qpos0 (wheels touching the road at z = 0): static split by the
    # centre of mass' place between the axles; braking at a moves m a h / L of load onto the front axle.
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    com = data.subtree_com[chassis]
    wheel_x = np.array([data.xpos[model.geom_bodyid[_id(model, G, f"{car}/wheel_{w}")], 0] for w in WHEELS])
    front_x, rear_x = wheel_x[:2].mean(), wheel_x[2:].mean()
    wheelbase = front_x - rear_x
    front_share = (com[0] - rear_x) / wheelbase
    axle_load = mass * GRAVITY_MPS2 * np.array([front_share, front_share, 1 - front_share, 1 - front_share]) / 2
    return CarAddress(
        name=car,
        qpos_x=int(model.jnt_qposadr[joint["slide_x"]]),
        qpos_z=int(model.jnt_qposadr[joint["slide_z"]]),
        qpos_pitch=int(model.jnt_qposadr[joint["pitch"]]),
        qvel_x=int(model.jnt_dofadr[joint["slide_x"]]),
        wheel_qvel=np.array([model.jnt_dofadr[j] for j in wheel_joints]),
        wheel_qpos=np.array([model.jnt_qposadr[j] for j in wheel_joints]),
        actuators=np.array([_id(model, A, f"{car}/drive_{w}") for w in WHEELS]),
        tyre_pairs=np.array([_id(model, P, f"{car}/tyre_{w}") for w in WHEELS]),
        chassis_x0_m=float(model.body_pos[chassis, 0]),
        half_length_m=float(model.geom_size[chassis_geom, 0]),
        wheel_radius_m=radius,
        mass_kg=mass,
        effective_mass_kg=mass + len(WHEELS) * wheel_inertia / radius**2,
        wheel_inertia_kgm2=wheel_inertia,
        static_wheel_load_n=axle_load,
        load_transfer_n_per_mps2=mass * float(com[2]) / wheelbase / 2,
    )


@dataclasses.dataclass(frozen=True)
class HighwayModel:
    """The compiled highway scene with every address the rest of mjarl needs."""

    model: mujoco.MjModel
    cars: dict[str, CarAddress]  # car name -> CarAddress
    rear_end_sensor: int  # sensordata address of the chassis-chassis contact sensor
    rest_z_m: float  # chassis slide_z at rest on the road (contact compliance), for clean starts
    rest_pitch_rad: float

    @property
    def follower(self) -> CarAddress:
        """The car under test."""
        return self.cars["follower"]

    @property
    def lead(self) -> CarAddress:
        """The car ahead (scripted or adversarial)."""
        return self.cars["lead"]

    @property
    def physics_timestep_s(self) -> float:
        """MuJoCo timestep in seconds."""
        return float(self.model.opt.timestep)

    @functools.cached_property
    def kernel_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """Both cars' addresses and constants as the kernels read them (`mjarl.sim.kernels.tables`)."""
        return kernels.tables([self.follower, self.lead])


@functools.lru_cache(maxsize=4)
def load_highway(xml_path: str | None = None) -> HighwayModel:
    """Compile the highway scene (cached: an MjModel is only read after this) and resolve its addresses."""
    path = Path(xml_path) if xml_path else resources.highway_xml()
    model = mujoco.MjModel.from_xml_path(str(path))
    views.paint_follower(model)  # drawing only: the follower in blue, so the two cars are told apart
    if model.nuserdata < len(USERDATA_FIELDS):
        raise ModelError(f'{path} must declare <size nuserdata="{len(USERDATA_FIELDS)}"/>')
    cars = {car: _resolve_car(model, car) for car in CARS}
    sensor = _id(model, mujoco.mjtObj.mjOBJ_SENSOR, "rear_end")
    rest_z, rest_pitch = _settle(model, cars["follower"])
    return HighwayModel(
        model=model,
        cars=cars,
        rear_end_sensor=int(model.sensor_adr[sensor]),
        rest_z_m=rest_z,
        rest_pitch_rad=rest_pitch,
    )


def _settle(model: mujoco.MjModel, car: CarAddress) -> tuple[float, float]:
    """Let a car sink into its tyre contacts for 2 s at rest; return its resting height and pitch."""
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, int(round(2.0 / model.opt.timestep)))
    return float(data.qpos[car.qpos_z]), float(data.qpos[car.qpos_pitch])


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """Limits of the longitudinal controller that turns a desired acceleration into wheel actions."""

    max_accel_mps2: float = 3.0
    """Largest drive acceleration any car may request, m/s^2 (a mid-size car's 0-100 km/h in ~9 s)."""
    max_decel_mps2: float = 9.0
    """Largest braking deceleration any car may request, m/s^2; tyres cap it at mu g anyway."""
    front_brake_share: float = 0.6
    """Fraction of the brake torque on the front axle (the rest on the rear), as in passenger cars."""
    abs_grip_fraction: float = 0.98
    """With anti-lock brakes (TaskSpec.brakes = "abs"), the fraction of its tyre's adhesion limit
    mu N R that a wheel's brake torque may reach. 1.0 puts the tyres on the edge of the friction cone
    and they start to slide (measured: 9 to 13 % short of mu g at 10-40 ms steps); 0.995 still held."""

    def __post_init__(self) -> None:
        if not self.max_accel_mps2 > 0 or not self.max_decel_mps2 > 0:
            raise ConfigError(
                f"controller limits must be positive, got max_accel_mps2={self.max_accel_mps2}, "
                f"max_decel_mps2={self.max_decel_mps2}"
            )
        if not 0.0 <= self.front_brake_share <= 1.0:
            raise ConfigError(f"front_brake_share must be in [0, 1], got {self.front_brake_share}")
        if not 0.0 < self.abs_grip_fraction <= 1.0:
            raise ConfigError(f"abs_grip_fraction must be in (0, 1], got {self.abs_grip_fraction}")

    @functools.cached_property
    def kernel_params(self) -> np.ndarray:
        """[max accel, max decel, ABS grip fraction, brake share of each wheel (WHEELS order)], as the
        controller kernel (`mjarl.sim.kernels`) reads them."""
        share = self.front_brake_share
        return np.array([self.max_accel_mps2, self.max_decel_mps2, self.abs_grip_fraction,
                         *([share / 2] * 2 + [(1 - share) / 2] * 2)])


def apply_controller(
    car: CarAddress,
    accel_cmd_mps2: np.ndarray,
    ctrl: np.ndarray,
    dof_frictionloss: np.ndarray,
    config: ControllerConfig,
    abs_friction: np.ndarray | None = None,
) -> np.ndarray:
    """Write one car's wheel actions for a desired acceleration in every world; return the clipped command.

    Positive commands become equal drive torques on the four wheels, tau = m_eff a R / 4, which is exact
    while the tyres grip (the model has no drag). Negative commands become Coulomb friction on the wheel
    hinges (`dof_frictionloss`), split front/rear: friction opposes rotation, locks a wheel whose brake
    torque exceeds what the tyre can transmit (the car then slides at mu g) and holds a stopped car
    without driving it backwards, as a signed motor torque would. Shapes: accel (N,), ctrl (N, nu),
    dof_frictionloss (N, nv).

    Anti-lock brakes: given `abs_friction`, each tyre's road friction (N, 4), every wheel's brake torque
    is further limited to `config.abs_grip_fraction` of what its tyre can transmit, mu N R, plus the
    torque that decelerates the wheel itself. N is the static load plus the load transfer at the
    deceleration the car will reach, min(request, grip fraction x mu g). That is where an ideal per-wheel
    ABS holds each tyre (the front/rear split stays as it is): the wheels keep rolling at peak grip and
    the tyre contacts never slide. It matters for MuJoCo: a sliding elliptic-cone contact lifts the
    wheel, and with the contact as the only suspension a skidding car bounces, which at 8 to 40 ms steps
    costs 7 to 14 % of the friction-limited deceleration (benchmarks/physics_settings.py). Python sets
    the limit once per control step; a wheel that a passing load dip locks spins up again, since its
    brake is below what the sliding tyre pulls it with.
    """
    accel = np.asarray(accel_cmd_mps2, dtype=np.float64)
    out = np.empty(len(accel))
    car_i, car_f = kernels.tables([car])
    mu = np.zeros((len(accel), 4)) if abs_friction is None else np.asarray(abs_friction, dtype=np.float64)
    kernels.controller(car_i[0], car_f[0], config.kernel_params, accel, ctrl, dof_frictionloss, mu,
                       abs_friction is not None, out)
    return out
