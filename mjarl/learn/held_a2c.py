"""The paper's framework posed so that it learns: an advantage actor-critic with the Table I LSTM actor,
trained online on every world of its run, whose decisions are held for seconds and whose reward counts
only what gets the follower closer than it has been in the episode.

Read top to bottom: the config, the reward and the returns, then `HeldA2C`, L learners (a pack; a run
alone is a pack of one) that collect `n_decisions` decisions in every world with one network call per
decision and make one critic and one actor update per rollout.

Why each choice (docs/a2c.md measures what each adds, with seeds):

- **Held decisions.** The Table I agent draws a new Gaussian acceleration every 40 ms, which the car's
  inertia averages out: its exploration never brakes for seconds. Here one decision holds for
  `decision_s`, so the initial policy already drives coherent manoeuvres, and gamma per decision sees
  a whole set-up (pull away, the follower speeds up, brake) of tens of seconds.
- **Target speed.** The held action is a target lead speed within the task's range, reached at up to
  the task's acceleration limits (a proportional law with `speed_gain_per_s`); `action="accel"` holds
  an acceleration instead. The lead's speed is v_f + v_rel of the paper's observation.
- **Record reward.** Per decision, how much the episode's lowest t_h so far fell during it, plus
  `collision_bonus_s` at a collision (t_h 0): an episode's return is its start t_h minus its lowest t_h
  (plus the bonus), so the objective is the episode's minimum headway, and a set-up that opens the gap
  costs nothing. The paper's min(1/t_h, 100) pays for staying close at every step, which punishes every
  set-up that leads to a crash (`reward="inverse_headway"` keeps it, summed over the decision's seconds).
- **An asymmetric critic.** The critic also sees the episode's lowest t_h so far and the elapsed share of
  the episode (the record reward depends on both); the actor sees only the paper's [v_f, a_f, v_rel,
  t_h]. An episode's end is terminal (the critic knows the time), so no bootstrap past it.
- GAE over the rollout, advantages normalised per learner and update, gradient norms clipped.

The numerics are `mjarl.nn.stacked`'s and `mjarl.nn.exact`'s (the same bytes on every x86-64 machine,
alone or packed): every sum that feeds back into the weights is a fixed-order `exact.rows_sum`.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable

import numpy as np
import torch

from mjarl.episodes.arena import Arena
from mjarl.errors import ConfigError, check_number
from mjarl.learn.a2c import gaussian_entropy, policy_loss_grads, restore_learner, scale_obs
from mjarl.learn.self_imitation import SelfImitation
from mjarl.nn import exact, nets, stacked
from mjarl.sim.core import HEADWAY_SPEED_FLOOR_MPS

ACTIONS = ("target_speed", "accel")
REWARDS = ("record", "closing_record", "inverse_headway")
VERSION = "a2c v3"
"""The numerics and formulation of `HeldA2C`; a change that alters results gives a new version, and
folders of an older one are refused by name. v2: self-imitation by default (`self_imitation=false` runs
v1's formulation in a new folder); v3: exploration draws kept 4 s instead of 10 and learning rates 3e-3
instead of 1e-3 (`noise_hold_s=10 actor_lr=1e-3 critic_lr=1e-3` run v2's)."""
CENTRED_ACCEL_SCALE, CENTRED_SPEED_SCALE = 3.0, 5.0
"""`centred_observations`: a_f in units of 3 m/s^2, v_rel in units of 5 m/s."""
CENTRED_HEADWAY_S, CENTRED_HEADWAY_SCALE, CENTRED_HEADWAY_CLIP_S = 2.0, 1.0, 6.0
"""`centred_observations`: t_h - 2 s, in s, with t_h clipped at 6 s (far behind)."""
CONTEXT = 3
"""The critic's inputs beyond the observation: the episode's lowest t_h so far (scaled as t_h is), the
elapsed share of the episode and the road's friction."""


@dataclasses.dataclass(frozen=True)
class HeldA2CConfig:
    """Settings of the `a2c` adversary (`mjarl adversaries --settings`)."""

    decision_s: float = 1.0
    """Seconds each decision is held (whole control steps; the action repeat)."""
    action: str = "target_speed"
    """What a decision holds: "target_speed" (a lead speed in the task's range, reached within its
    acceleration limits) or "accel" (a lead acceleration in the task's limits, as the paper's action)."""
    noise_hold_s: float = 4.0
    """Seconds an exploration draw is kept, decision after decision (and redrawn when an episode starts):
    the mean can change every decision while the noise keeps one direction for seconds, as SB3's gSDE
    (`sde_sample_freq`) does; at `decision_s` the draws are independent, as the paper's are. 4 s (v3; v2
    kept 10 s): shorter than the phases of the manoeuvres it has to find, such as `acc_iso15622`'s three
    brake-and-accelerate cycles held 3-5 s each (benchmarks/acc_resonance.py, docs/a2c.md)."""
    speed_gain_per_s: float = 1.0
    """Target speed: the lead's acceleration is this times (target - speed), within the limits."""
    reward: str = "record"
    """"record": the fall of the episode's lowest t_h during the decision, in s; "inverse_headway": the
    paper's min(1/t_h, 100) summed over the decision's control steps, times the control step in s;
    "closing_record": "record" of the closing headway (`closing_headway`), which is t_h less the time the
    follower's closing speed would take up if it braked at `closing_brake_mps2`, so a follower that
    arrives fast scores as close on a dry road as it would crash on a slippery one."""
    closing_brake_mps2: float = 3.9
    """"closing_record": the follower's braking, m/s^2, that the closing speed is shed at (3.9: the
    lowest road's, mu 0.4)."""
    collision_bonus_s: float = 1.0
    """Added to a decision's reward when a collision ends the episode in it."""
    gamma: float = 0.98
    """Discount per decision."""
    gae_lambda: float = 0.95
    """lambda of the generalised advantage estimate (1: n-step returns to the rollout's end)."""
    n_decisions: int = 8
    """Decisions per world per update."""
    actor_lr: float = 3e-3
    """RMSProp learning rate of the actor (v3; v2: 1e-3)."""
    critic_lr: float = 3e-3
    """RMSProp learning rate of the critic (v3; v2: 1e-3)."""
    mean_scale: float = 1.0
    """The Gaussian's mean is this times the actor's tanh output, in units of the action's half-range: above
    1 the mean can reach past the bounds, so a learned decision can be near-certain (the draw clipped to a
    bound) while the spread stays wide; at 1 with a spread of 2, no mean makes a bound likelier than 0.67."""
    sigma_start: float = 2.0
    """Largest exploration spread at the first update, in units of the action's half-range: the actor's
    variance head is capped at its square (no gradient beyond). Uncapped, the spread grows until most
    draws land beyond the action's bounds and clip to bang-bang, where the mean controls nothing."""
    sigma_end: float = 2.0
    """The cap after `sigma_decay_updates` updates (geometric in between, constant after)."""
    sigma_decay_updates: int = 150
    """Updates over which the cap falls from `sigma_start` to `sigma_end`."""
    entropy_coef: float = 1e-3
    """Weight of the Gaussian entropy bonus."""
    normalise_advantages: bool = True
    """Scale each learner's advantages of an update to mean 0 and standard deviation 1."""
    critic_context: bool = True
    """The critic also sees the episode's lowest t_h so far and the elapsed share of the episode."""
    max_grad_norm: float = 0.5
    """Clip each network's gradient norm to this (0: no clipping)."""
    rmsprop_alpha: float = 0.99
    """RMSProp decay."""
    rmsprop_eps: float = 1e-5
    """RMSProp epsilon."""
    mean_head_gain: float = 1.0
    """Scale of the mean head's initial weights (its bias sets the initial mean): below 1, the initial
    policy is nearly the same target in every state, whatever the inputs' scales (cleanrl and SB3 start
    their policy heads at 0.01)."""
    centred_observations: bool = False
    """Feed the networks each input centred and scaled to about [-1, 1] over the task's own ranges (v_f by
    the lead's speed range, t_h around 2 s); false: Table I's fixed scales, under which v_f / 30 and
    t_h / 5 vary by about 0.1 around a large constant, so that a ReLU body hardly tells states apart."""
    self_imitation: bool = True
    """After each update, `imitation_steps` more steps on decisions of its own past episodes whose return
    beat the critic's value (`mjarl.learn.self_imitation`, Oh et al. 2018)."""
    imitation_capacity: int = 8192
    """Self-imitation: decisions kept per learner (a ring: the oldest go first)."""
    imitation_batch: int = 256
    """Self-imitation: decisions per step, drawn uniformly from the ring."""
    imitation_steps: int = 4
    """Self-imitation: steps after each update, each on a fresh draw (tuning seeds 10-17: 1, 2 and 4 steps
    crashed `il_flaw` 5.6, 6.4 and 7.6 times a run, docs/a2c.md)."""
    imitation_value_coef: float = 0.01
    """Self-imitation: weight beta of the critic's loss 0.5 * max(R - V, 0)^2 (the paper's 0.01)."""
    hidden: int = 50
    """Units of the fully connected layers (Table I: 50)."""
    lstm: int = 16
    """LSTM units of the actor (Table I: 16)."""

    def __post_init__(self) -> None:
        check_number("decision_s", self.decision_s, 0.04, 60.0)
        if self.action not in ACTIONS:
            raise ConfigError(f"a2c.action must be one of {ACTIONS}, got {self.action!r}")
        if self.reward not in REWARDS:
            raise ConfigError(f"a2c.reward must be one of {REWARDS}, got {self.reward!r}")
        check_number("noise_hold_s", self.noise_hold_s, 0.04, 3600.0)
        check_number("speed_gain_per_s", self.speed_gain_per_s, 0, 100, low_open=True)
        check_number("collision_bonus_s", self.collision_bonus_s, 0, 1000)
        check_number("closing_brake_mps2", self.closing_brake_mps2, 0, 100, low_open=True)
        check_number("gamma", self.gamma, 0, 1)
        check_number("gae_lambda", self.gae_lambda, 0, 1)
        check_number("n_decisions", self.n_decisions, 1, 10_000, integer=True)
        for name in ("actor_lr", "critic_lr", "rmsprop_eps"):
            check_number(name, getattr(self, name), 0, 1, low_open=True)
        check_number("entropy_coef", self.entropy_coef, 0, 10)
        check_number("mean_scale", self.mean_scale, 0, 100, low_open=True)
        check_number("mean_head_gain", self.mean_head_gain, 0, 100)
        check_number("sigma_start", self.sigma_start, 0, 100, low_open=True)
        check_number("sigma_end", self.sigma_end, 0, 100, low_open=True)
        check_number("sigma_decay_updates", self.sigma_decay_updates, 1, 10**9, integer=True)
        check_number("max_grad_norm", self.max_grad_norm, 0, 1e6)
        check_number("rmsprop_alpha", self.rmsprop_alpha, 0, 1)
        check_number("imitation_capacity", self.imitation_capacity, 1, 10**7, integer=True)
        check_number("imitation_batch", self.imitation_batch, 1, 10**6, integer=True)
        check_number("imitation_value_coef", self.imitation_value_coef, 0, 100)
        check_number("imitation_steps", self.imitation_steps, 1, 100, integer=True)
        for name in ("hidden", "lstm"):
            check_number(name, getattr(self, name), 1, 100_000, integer=True)
        for name in ("normalise_advantages", "critic_context", "centred_observations", "self_imitation"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"a2c.{name} must be true or false, got {getattr(self, name)!r}")

    def decision_steps(self, control_timestep_s: float) -> int:
        """Control steps per decision."""
        return max(1, round(self.decision_s / control_timestep_s))

    def variance_cap(self, updates: np.ndarray) -> np.ndarray:
        """sigma's cap squared after `updates` updates, per learner."""
        share = np.minimum(updates, self.sigma_decay_updates) / self.sigma_decay_updates
        log_ratio = exact.log(np.array([self.sigma_end / self.sigma_start]))
        sigma = self.sigma_start * exact.exp(share * log_ratio)
        return sigma * sigma

    def noise_decisions(self, control_timestep_s: float) -> int:
        """Decisions an exploration draw is kept."""
        return max(1, round(self.noise_hold_s / (self.decision_steps(control_timestep_s) * control_timestep_s)))


def closing_headway(
    follower_speed_mps: np.ndarray, relative_speed_mps: np.ndarray, headway_s: np.ndarray, brake_mps2: float
) -> np.ndarray:
    """t_h less the closing speed's braking distance, v_closing^2 / (2 brake), over v_f, in s and at least
    0: the headway the follower would keep if it shed the closing speed at `brake_mps2` (t_h itself while
    the gap opens)."""
    closing = np.maximum(-relative_speed_mps, 0.0)
    speed = np.maximum(follower_speed_mps, HEADWAY_SPEED_FLOOR_MPS)
    return np.maximum(headway_s - closing * closing / (2.0 * brake_mps2 * speed), 0.0)


def gae(
    rewards: np.ndarray, ended: np.ndarray, values: np.ndarray, last_value: np.ndarray, gamma: float, lam: float
) -> np.ndarray:
    """Generalised advantages (Schulman et al. 2016) of (T, ...) rewards; an ended episode is terminal
    (its next value is 0), `last_value` is V of the state after the rollout."""
    advantages = np.empty_like(rewards)
    running = np.zeros_like(last_value)
    next_value = last_value
    for t in range(rewards.shape[0] - 1, -1, -1):
        live = ~ended[t]
        delta = rewards[t] + gamma * np.where(live, next_value, 0.0) - values[t]
        running = delta + gamma * lam * np.where(live, running, 0.0)
        advantages[t] = running
        next_value = values[t]
    return advantages


def clip_grad_norm(grads: dict[str, np.ndarray], limit: float) -> None:
    """`stacked.clip_grad_norm` with the squared norm summed in a fixed order (`exact.rows_sum`), so that
    the scale, which feeds back into the weights, is the same bytes on every CPU."""
    if limit <= 0:
        return
    count = next(iter(grads.values())).shape[0]
    total = np.zeros(count)
    for g in grads.values():
        flat = (g * g).reshape(count, -1, 1)
        total = total + exact.rows_sum(flat)[:, 0]
    scale = np.minimum(limit / (np.sqrt(total) + 1e-6), 1.0)
    for name, g in grads.items():
        grads[name] = g * scale.reshape(-1, *([1] * (g.ndim - 1)))


def _moments(advantages: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) per learner of (T, L, N) advantages, with fixed-order sums."""
    steps, count, n = advantages.shape
    flat = advantages.transpose(1, 0, 2).reshape(count, steps * n, 1)
    mean = exact.rows_sum(flat)[:, 0] / (steps * n)
    centred = advantages - mean[None, :, None]
    sq = (centred * centred).transpose(1, 0, 2).reshape(count, steps * n, 1)
    return mean, np.sqrt(exact.rows_sum(sq)[:, 0] / (steps * n))


def normalised(advantages: np.ndarray, moments: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(T, L, N) advantages scaled to mean 0, std 1 per learner, with fixed-order sums (`moments`: their
    `_moments`, when the caller has them already)."""
    mean, std = _moments(advantages) if moments is None else moments
    return (advantages - mean[None, :, None]) / (std[None, :, None] + 1e-8)


StepFn = Callable[[list], list]
"""Steps the learners' arenas: one acceleration array per learner (None: inactive) -> a `Step` per learner
(None: inactive)."""


def _initial(config: HeldA2CConfig, seeds: list[int], mid_x: float) -> tuple[dict, dict, list]:
    """(stacked actor, stacked critic, samplers), each learner initialised from its seed alone."""
    actors, critics, samplers = [], [], []
    critic_inputs = 4 + (CONTEXT if config.critic_context else 0)
    template_actor, template_critic = (
        nets.Actor(4, config.hidden, config.lstm),
        nets.Critic(critic_inputs, config.hidden),
    )
    for seed in seeds:
        init, sampling = np.random.SeedSequence([seed, 0xA2C]).spawn(2)
        rng = np.random.default_rng(init)
        actor, critic = stacked.initial_params(template_actor, rng), stacked.initial_params(template_critic, rng)
        actor["mu.bias"][:] = math.atanh(min(max(mid_x / config.mean_scale, -0.9), 0.9))
        if config.mean_head_gain != 1.0:
            actor["mu.weight"] *= config.mean_head_gain
        actors.append(actor)
        critics.append(critic)
        samplers.append(np.random.default_rng(sampling))
    stack = lambda ps: {k: np.concatenate([p[k] for p in ps]) for k in ps[0]}  # noqa: E731
    return stack(actors), stack(critics), samplers


class HeldA2C:
    """L learners, learner i driving the lead in every world of `arenas[i]` (one world count and task
    limits for all), seeded `seeds[i]`; each computes the bytes it computes alone."""

    def __init__(self, arenas: list[Arena], config: HeldA2CConfig, seeds: list[int]) -> None:
        specs = {(a.num_worlds, a.spec.lead_accel_mps2, a.spec.control_timestep_s) for a in arenas}
        if len(specs) > 1:
            raise ConfigError(
                f"packed a2c learners need one world count, acceleration range and control step, got {sorted(specs)}"
            )
        spec = arenas[0].spec
        if spec.agent != "lead":
            raise ConfigError(f"the a2c adversary drives the lead; task {spec.full_name} has agent={spec.agent!r}")
        self.arenas, self.config = arenas, config
        self.dt = spec.control_timestep_s
        self.hold = config.decision_steps(self.dt)
        self.accel_low, self.accel_high = spec.lead_accel_mps2
        # each learner's own speed range (runs of a pack may differ in it), (L, 1)
        self.speed_low = np.array([[a.spec.lead_speed_mps[0]] for a in arenas])
        self.speed_high = np.array([[a.spec.lead_speed_mps[1]] for a in arenas])
        self.speed_mid, self.speed_half = (self.speed_low + self.speed_high) / 2, (self.speed_high - self.speed_low) / 2
        # the initial mean action: the middle of the speed range, or 0 m/s^2 (holding speed)
        mid_x = (
            0.0
            if config.action == "target_speed"
            else float(
                np.clip((-self.accel_low - self.accel_high) / (self.accel_high - self.accel_low), -0.9, 0.9)
            )
        )
        self.actor, self.critic, self.samplers = _initial(config, seeds, mid_x)
        rms = {"alpha": config.rmsprop_alpha, "eps": config.rmsprop_eps}
        self.actor_opt = stacked.RMSProp(self.actor, config.actor_lr, **rms)
        self.critic_opt = stacked.RMSProp(self.critic, config.critic_lr, **rms)
        count, n = len(arenas), arenas[0].num_worlds
        self.updates = np.zeros(count, dtype=np.int64)
        self.state = (np.zeros((count, n, config.lstm)), np.zeros((count, n, config.lstm)))
        self.starts = np.ones((count, n), dtype=bool)  # a decision begins an episode
        self.record = np.zeros((count, n))  # the episode's lowest t_h (closing headway, margin) so far
        self.objectives: list = [None] * count
        """Per learner, requirements (`mjarl.testing.methods.objective.Objective`) whose least margin the
        record reward follows instead of t_h; None: t_h (or the closing headway)."""
        self.noise = np.zeros((count, n))  # the exploration draw in force
        self.noise_age = np.zeros((count, n), dtype=np.int64)  # decisions it has been in force
        self.noise_every = config.noise_decisions(self.dt)
        self.memory = None
        if config.self_imitation:
            dims = {"actor_in": 4, "critic_in": 4 + (CONTEXT if config.critic_context else 0), "h": config.lstm,
                    "c": config.lstm, "x": 0, "reward": 0}
            longest = -(-spec.episode_steps // self.hold) + 1  # decisions an episode can span
            self.memory = SelfImitation(count, n, longest, dims, config.imitation_capacity, seeds)
        self.advantage_scale = np.ones(count)  # the std of the last update's advantages, per learner
        for arena in arenas:
            arena.reset()

    # --- acting ----------------------------------------------------------------------------------------
    def _views(self) -> np.ndarray:
        """(L, N, 4) raw observations [v_f, a_f, v_rel, t_h] of every arena's worlds now."""
        return np.stack([arena.obs.agent_vector().astype(np.float64) for arena in self.arenas])

    def _inputs(self, views: np.ndarray) -> np.ndarray:
        """The networks' view of raw observations (L, N, 4)."""
        if not self.config.centred_observations:
            return scale_obs(views)
        headway = np.minimum(views[..., 3], CENTRED_HEADWAY_CLIP_S)
        return np.stack(
            [
                (views[..., 0] - self.speed_mid) / self.speed_half,
                views[..., 1] / CENTRED_ACCEL_SCALE,
                views[..., 2] / CENTRED_SPEED_SCALE,
                (headway - CENTRED_HEADWAY_S) / CENTRED_HEADWAY_SCALE,
            ],
            axis=-1,
        )

    def _critic_inputs(self, views: np.ndarray) -> np.ndarray:
        obs = self._inputs(views)
        if not self.config.critic_context:
            return obs
        elapsed = np.stack([a.episode_step / a.spec.episode_steps for a in self.arenas])
        if self.config.centred_observations:
            record = (np.minimum(self.record, CENTRED_HEADWAY_CLIP_S) - CENTRED_HEADWAY_S) / CENTRED_HEADWAY_SCALE
        else:
            record = np.minimum(self.record, nets.HEADWAY_CLIP_S) / float(nets.OBS_SCALE[3])
        friction = np.stack([a.obs.friction for a in self.arenas])
        return np.concatenate([obs, record[..., None], elapsed[..., None], friction[..., None]], axis=-1)

    def _start_record(self, views: np.ndarray) -> np.ndarray:
        """(L, N) what each world's record starts at when an episode's first decision is taken."""
        start = self._closeness(views[..., 0], views[..., 2], views[..., 3])
        for i, objective in enumerate(self.objectives):
            if objective is not None and objective.searches:
                arena = self.arenas[i]
                start[i] = objective.margin(arena.obs, arena.episode_step)
        return start

    def _closeness(self, follower_speed: np.ndarray, relative_speed: np.ndarray, headway: np.ndarray) -> np.ndarray:
        """What the record reward keeps the episode's lowest of: t_h, or the closing headway."""
        if self.config.reward != "closing_record":
            return headway
        return closing_headway(follower_speed, relative_speed, headway, self.config.closing_brake_mps2)

    def _command(self, held: np.ndarray, views: np.ndarray) -> np.ndarray:
        """(L, N) lead accelerations, m/s^2, for held normalised actions `held` in [-1, 1]."""
        if self.config.action == "accel":
            return self.accel_low + (held + 1.0) * 0.5 * (self.accel_high - self.accel_low)
        target = self.speed_low + (held + 1.0) * 0.5 * (self.speed_high - self.speed_low)
        lead_speed = views[..., 0] + views[..., 2]
        return np.clip(self.config.speed_gain_per_s * (target - lead_speed), self.accel_low, self.accel_high)

    # --- one rollout and one update --------------------------------------------------------------------
    def collect_and_update(self, step_fn: StepFn, active: np.ndarray, on_steps: list, on_resets: list) -> list:
        """`n_decisions` decisions in every world of every active learner's arena, then one update of each
        of their networks; inactive learners stand still. `on_steps[i](step, ended, intent)` after each
        control step, `on_resets[i](rows)` after ended worlds restarted (either may be None)."""
        cfg, n = self.config, self.arenas[0].num_worlds
        state0, state = self.state, self.state
        seq: dict[str, list] = {k: [] for k in ("critic_in", "x", "reward", "ended", "mu", "var")}
        caches = []
        cap = cfg.variance_cap(self.updates)
        for _ in range(cfg.n_decisions):
            views = self._views()
            # an episode's record starts at its first decision
            self.record = np.where(self.starts, self._start_record(views), self.record)
            critic_in = self._critic_inputs(views)
            inputs = self._inputs(views)[None]
            entering = tuple(np.where(self.starts[..., None], 0.0, part) for part in state)
            mu, var, state, cache = stacked.Actor.forward(self.actor, inputs, state, self.starts[None])
            mu = cfg.mean_scale * mu
            var = np.minimum(var, cap[None, :, None])
            caches.append(cache)
            fresh = np.stack(
                [s.standard_normal(n) if on else np.zeros(n) for s, on in zip(self.samplers, active, strict=True)]
            )
            redraw = self.starts | (self.noise_age >= self.noise_every)
            live = active[:, None]
            self.noise = np.where(redraw & live, fresh, self.noise)
            self.noise_age = np.where(live, np.where(redraw, 1, self.noise_age + 1), self.noise_age)
            x = mu[0] + np.sqrt(var[0]) * self.noise
            reward, ended = self._hold(np.clip(x, -1.0, 1.0), step_fn, active, on_steps, on_resets)
            for key, value in zip(seq, (critic_in, x, reward, ended, mu[0], var[0]), strict=True):
                seq[key].append(value)
            if self.memory is not None:
                decision = {"actor_in": inputs[0], "critic_in": critic_in, "h": entering[0], "c": entering[1],
                            "x": x, "reward": reward}
                self.memory.add(decision, active)
                self.memory.episodes_ended(ended & active[:, None], cfg.gamma)
            self.starts = ended
        keep = active[:, None, None]
        self.state = (np.where(keep, state[0], state0[0]), np.where(keep, state[1], state0[1]))
        last_value = stacked.Critic.forward(self.critic, self._critic_inputs(self._views()))[0]
        metrics = self._update(active, {k: np.stack(v) for k, v in seq.items()}, last_value, caches, cap)
        if self.memory is not None:
            for _ in range(cfg.imitation_steps):
                self._imitate(active, cap)
        self.updates += active
        return [m if on else None for m, on in zip(metrics, active, strict=True)]

    def _hold(
        self, held: np.ndarray, step_fn: StepFn, active: np.ndarray, on_steps: list, on_resets: list
    ) -> tuple[np.ndarray, np.ndarray]:
        """Drive one decision's control steps; (reward, ended) per world. A world whose episode ends
        within it holds its speed (0 m/s^2) in its new episode until the next decision."""
        cfg, shape = self.config, (len(self.arenas), self.arenas[0].num_worlds)
        reward, ended = np.zeros(shape), np.zeros(shape, dtype=bool)
        for _ in range(self.hold):
            views = self._views()
            accel = np.where(ended, 0.0, self._command(held, views))
            steps = step_fn([accel[i] if on else None for i, on in enumerate(active)])
            for i, step in enumerate(steps):
                if step is None:
                    continue
                live = ~ended[i]
                headway = np.maximum(step.obs.headway_s, 0.0)
                objective = self.objectives[i]
                if objective is not None and objective.searches:
                    # a moment outside every requirement's window scores NO_MARGIN: the record starts at
                    # the first moment inside one, and a collision is the margin its signals give
                    low = np.minimum(self.record[i], objective.margin(step.obs, self.arenas[i].episode_step))
                    opened = self.record[i] < objective.ceiling
                    reward[i] += np.where(live & opened, self.record[i] - low, 0.0)
                    self.record[i] = np.where(live, low, self.record[i])
                elif cfg.reward in ("record", "closing_record"):
                    now = self._closeness(step.obs.follower_speed_mps, step.obs.relative_speed_mps, headway)
                    low = np.minimum(self.record[i], np.where(step.terminated, 0.0, now))
                    reward[i] += np.where(live, self.record[i] - low, 0.0)
                    self.record[i] = np.where(live, low, self.record[i])
                else:
                    reward[i] += np.where(live, np.asarray(step.reward, dtype=np.float64) * self.dt, 0.0)
                reward[i] += np.where(live & step.terminated, cfg.collision_bonus_s, 0.0)
                done = live & (step.terminated | step.truncated)
                if on_steps[i] is not None:
                    on_steps[i](step, done, None)
                ended[i] |= done
                if done.any():
                    rows = self.arenas[i].reset_ended(done)
                    if on_resets[i] is not None:
                        on_resets[i](rows)
        return reward, ended

    def _update(
        self, active: np.ndarray, seq: dict, last_value: np.ndarray, caches: list, cap: np.ndarray
    ) -> list[dict]:
        cfg = self.config
        steps, count, n = seq["reward"].shape
        rows = steps * n
        flat_in = seq["critic_in"].transpose(1, 0, 2, 3).reshape(count, rows, -1)
        values_flat, cache = stacked.Critic.forward(self.critic, flat_in)
        values = values_flat.reshape(count, steps, n).transpose(1, 0, 2)
        advantages = gae(seq["reward"], seq["ended"], values, last_value, cfg.gamma, cfg.gae_lambda)
        returns = advantages + values
        error = values - returns
        dvalue = (2.0 * error / rows).transpose(1, 0, 2).reshape(count, rows)
        grads = stacked.Critic.backward(self.critic, cache, dvalue)
        clip_grad_norm(grads, cfg.max_grad_norm)
        self.critic_opt.step(self.critic, grads, active)

        policy_adv = advantages
        if cfg.normalise_advantages:
            moments = _moments(advantages)
            policy_adv = normalised(advantages, moments)
            # self-imitation's gaps are divided by it, to be in the units the policy step had
            self.advantage_scale = np.where(active, moments[1], self.advantage_scale)
        loss, dmu, dvar = policy_loss_grads(seq["x"], seq["mu"], seq["var"], policy_adv, cfg.entropy_coef)
        dvar = np.where(seq["var"] < cap[None, :, None], dvar, 0.0)  # the cap passes no gradient
        grads = stacked.Actor.backward(self.actor, stacked.Actor.join(caches), cfg.mean_scale * dmu, dvar)
        clip_grad_norm(grads, cfg.max_grad_norm)
        self.actor_opt.step(self.actor, grads, active)
        entropy = gaussian_entropy(seq["var"])
        return [
            {
                "value_loss": float((error[:, i] ** 2).mean()),
                "policy_loss": float(loss[i]),
                "reward": float(seq["reward"][:, i].mean()),
                "entropy": float(entropy[:, i].mean()),
                "sigma": float(np.sqrt(seq["var"][:, i]).mean()),
            }
            for i in range(count)
        ]

    def _imitate(self, active: np.ndarray, cap: np.ndarray) -> None:
        """One self-imitation step of every active learner whose ring holds a batch."""
        cfg = self.config
        batch, ready = self.memory.sample(cfg.imitation_batch, active)
        if not ready.any():
            return
        values, cache = stacked.Critic.forward(self.critic, batch["critic_in"])
        better = np.maximum(batch["ret"] - values, 0.0)  # (L, M): what the decision beat V by
        if cfg.normalise_advantages:
            better = better / (self.advantage_scale[:, None] + 1e-8)
        grads = stacked.Critic.backward(self.critic, cache, -cfg.imitation_value_coef * better / cfg.imitation_batch)
        clip_grad_norm(grads, cfg.max_grad_norm)
        self.critic_opt.step(self.critic, grads, ready)
        mu, var, _, cache = stacked.Actor.forward(self.actor, batch["actor_in"][None], (batch["h"], batch["c"]))
        mu, var = cfg.mean_scale * mu, np.minimum(var, cap[None, :, None])
        _, dmu, dvar = policy_loss_grads(batch["x"][None], mu, var, better[None], 0.0)
        dvar = np.where(var < cap[None, :, None], dvar, 0.0)
        grads = stacked.Actor.backward(self.actor, cache, cfg.mean_scale * dmu, dvar)
        clip_grad_norm(grads, cfg.max_grad_norm)
        self.actor_opt.step(self.actor, grads, ready)

    # --- checkpoints -----------------------------------------------------------------------------------
    def state_dict(self, index: int = 0) -> dict:
        """Learner `index`'s whole state (tensors, strings, numbers: loads with weights_only); the same
        alone and packed."""

        def tensors(params: dict) -> dict:
            return {k: torch.from_numpy(v[index].copy()) for k, v in params.items()}

        return {
            "numerics": VERSION,
            "actor": tensors(self.actor),
            "critic": tensors(self.critic),
            "actor_opt": tensors(self.actor_opt.square_avg),
            "critic_opt": tensors(self.critic_opt.square_avg),
            "sampler": json.dumps(self.samplers[index].bit_generator.state),
            "updates": int(self.updates[index]),
            "lstm": [torch.from_numpy(s[index].copy()) for s in self.state],
            "starts": torch.from_numpy(self.starts[index].copy()),
            "record": torch.from_numpy(self.record[index].copy()),
            "noise": torch.from_numpy(self.noise[index].copy()),
            "noise_age": torch.from_numpy(self.noise_age[index].copy()),
            **({} if self.memory is None else {"imitation": self.memory.state_dict(index),
                                               "advantage_scale": float(self.advantage_scale[index])}),
        }

    def load_state_dict(self, state: dict, index: int = 0) -> None:
        """Restore `state_dict(index)` into learner `index`."""
        if state.get("numerics") != VERSION:
            raise ValueError(f"an a2c state of {state.get('numerics')!r}; this is {VERSION!r}")
        restore_learner(self, state, index)
        self.starts[index], self.record[index] = state["starts"].numpy(), state["record"].numpy()
        self.noise[index], self.noise_age[index] = state["noise"].numpy(), state["noise_age"].numpy()
        if self.memory is not None:
            self.memory.load_state_dict(state["imitation"], index)
            self.advantage_scale[index] = float(state["advantage_scale"])

    def actor_module(self, index: int = 0) -> nets.Actor:
        """Learner `index`'s actor as a torch `nets.Actor` (float32), to export or probe it."""
        return stacked.to_module(self.actor, index, nets.Actor(4, self.config.hidden, self.config.lstm))
