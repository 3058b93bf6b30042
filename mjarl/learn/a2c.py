"""Advantage actor-critic with an LSTM actor, as in the paper (Table I), on the batched core.

Read top to bottom: the config, the two losses, the n-step returns, then `A2C`, which collects n steps in
all N worlds of an `Arena` with one batched network call per step and makes one actor and one critic
update (separate RMSProp optimisers) per rollout. The agent's action is a normalised x ~ N(mu, sigma^2);
the car gets clip(x, -1, 1) mapped onto its acceleration range (`normalised_to_accel`). Both the adversary (agent =
lead) and the RL follower (agent = follower) train with this.

The networks are `mjarl.nn.stacked`'s: float64 numpy with hand-written gradients, built from
`mjarl.nn.exact` so that a run gives the same bytes on every x86-64 machine and a learner gives the same
bytes alone and packed with others (`A2CLearners` is L learners; `A2C` is one). Exploration noise comes
from a numpy generator per learner (torch's normal sampler is chosen per CPU), and so do the initial
weights (torch's default distributions: `stacked.initial_params`), from independent streams of the seed.

Choices where the paper is silent: observations scaled by fixed constants (`mjarl.nn.nets.scale_obs`);
n = 20 steps (0.8 s) per rollout, each step bootstrapping from the rollout's end (Mnih et al. 2016);
episodes that hit the time limit bootstrap from the value of their final observation, collisions from 0;
the LSTM state is carried across rollouts (truncated BPTT) and zeroed where an episode starts; the mean
head's bias starts at the action of 0 m/s^2, so that an untrained agent holds its speed rather than
braking at the middle of its range (an RL follower that starts by braking falls back to where its
reward carries no gradient).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable

import numpy as np
import torch

from mjarl.episodes.arena import Arena, joined_step
from mjarl.errors import check_number
from mjarl.nn import exact, nets, stacked
from mjarl.nn.actions import normalised_to_accel


@dataclasses.dataclass(frozen=True)
class A2CConfig:
    """Hyperparameters; defaults are the paper's Table I."""

    actor_lr: float = 1e-4
    """RMSProp learning rate of the actor."""
    critic_lr: float = 1e-2
    """RMSProp learning rate of the critic."""
    gamma: float = 0.99
    """Discount factor."""
    entropy_coef: float = 1e-4
    """beta, weight of the Gaussian entropy bonus."""
    rmsprop_eps: float = 1e-10
    """RMSProp epsilon."""
    rmsprop_alpha: float = 0.9
    """RMSProp decay."""
    rmsprop_momentum: float = 0.0
    """RMSProp momentum."""
    n_steps: int = 20
    """Control steps per world per update (the n of the n-step advantage)."""
    hidden: int = 50
    """Units of the fully connected layers."""
    lstm: int = 16
    """LSTM units of the actor."""
    max_grad_norm: float = 0.0
    """If > 0, clip each network's gradient norm to this (the paper does not; 0 keeps it off)."""

    def __post_init__(self) -> None:
        for name in ("actor_lr", "critic_lr"):
            check_number(name, getattr(self, name), 0, 1, low_open=True)
        check_number("gamma", self.gamma, 0, 1)
        check_number("entropy_coef", self.entropy_coef, 0, 10)
        check_number("rmsprop_eps", self.rmsprop_eps, 0, 1, low_open=True)
        check_number("rmsprop_alpha", self.rmsprop_alpha, 0, 1)
        check_number("rmsprop_momentum", self.rmsprop_momentum, 0, 1)
        for name in ("n_steps", "hidden", "lstm"):
            check_number(name, getattr(self, name), 1, 100_000, integer=True)
        check_number("max_grad_norm", self.max_grad_norm, 0, 1e6)


VERSION = "paper v2"
"""The learner's numerics: v2 is mjarl.nn.stacked (numpy, machine-independent); v1 was torch's (0.4 and
before), whose runs differ in the last bits from machine to machine and cannot be resumed by v2."""

_TWO_PI = 2.0 * math.pi
_SCALE = nets.OBS_SCALE.numpy().astype(np.float64)


def scale_obs(obs: np.ndarray) -> np.ndarray:
    """Raw [..., 4] [v_f, a_f, v_rel, t_h] scaled as `mjarl.nn.nets.scale_obs` scales them (t_h clipped)."""
    out = np.array(obs, dtype=np.float64)
    out[..., 3] = np.minimum(out[..., 3], nets.HEADWAY_CLIP_S)
    return out / _SCALE


def gaussian_entropy(var: np.ndarray) -> np.ndarray:
    """H = 0.5 (log(2 pi sigma^2) + 1)."""
    return 0.5 * (exact.log(_TWO_PI * var) + 1.0)


def gaussian_log_prob(x: np.ndarray, mu: np.ndarray, var: np.ndarray) -> np.ndarray:
    """log N(x; mu, sigma^2)."""
    return -0.5 * ((x - mu) * (x - mu) / var + exact.log(_TWO_PI * var))


def policy_loss_grads(x, mu, var, advantage, entropy_coef) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per learner, the mean over (T, N) of -log pi(a|s) A - beta H (A a constant), and its gradients
    with respect to mu and var. Arrays are (T, L, N); the loss is (L,)."""
    count = x.shape[0] * x.shape[2]
    loss = (-gaussian_log_prob(x, mu, var) * advantage - entropy_coef * gaussian_entropy(var)).sum(axis=(0, 2)) / count
    diff = x - mu
    dmu = -advantage * diff / var / count
    dvar = (-advantage * (0.5 * diff * diff / (var * var) - 0.5 / var) - entropy_coef * 0.5 / var) / count
    return loss, dmu, dvar


def n_step_returns(rewards, ended, tail_values, last_value, gamma) -> np.ndarray:
    """R_t = r_t + gamma * (tail_t if the episode ended at t else R_{t+1}), with R_T = V(s_T).

    rewards, ended (bool) and tail_values are (T, ...): tail_t is V(final observation) where an episode
    hit the time limit at t and 0 where it ended in a collision. last_value is V(s_T), (...).
    """
    returns = np.empty_like(rewards)
    running = last_value
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + gamma * np.where(ended[t], tail_values[t], running)
        returns[t] = running
    return returns


StepFn = Callable[[list], list]
"""Steps the learners' arenas: one acceleration array per learner (None for inactive ones) -> a `Step`
per learner (None for inactive ones)."""


def alone(arena: Arena) -> tuple[StepFn, np.ndarray]:
    """The `step_fn` and `active` flags of one learner on `arena`, stepped by itself (a pack of one): every
    learner here collects by one signature, `learner.collect_and_update(*alone(arena), [on_step], [None])`."""
    return (lambda actions: [arena.step(actions[0])]), np.ones(1, dtype=bool)


def _tensors(params: dict[str, np.ndarray], index: int) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(v[index].copy()) for k, v in params.items()}


def _initial_learners(config: A2CConfig, seeds: list[int], action_low: float,
                      action_high: float) -> tuple[dict, dict, list[np.random.Generator]]:
    """(stacked actor parameters, stacked critic parameters, samplers) of one fresh learner per seed: each
    initialised from its seed as it would be alone, the actor's mean action starting at 0 m/s^2."""
    mid, half = (action_low + action_high) / 2, (action_high - action_low) / 2
    actors, critics, samplers = [], [], []
    template_actor, template_critic = nets.Actor(4, config.hidden, config.lstm), nets.Critic(4, config.hidden)
    for seed in seeds:
        init, sampling = np.random.SeedSequence(seed).spawn(2)
        rng = np.random.default_rng(init)
        actor, critic = stacked.initial_params(template_actor, rng), stacked.initial_params(template_critic, rng)
        # start from a mean action of 0 m/s^2: an untrained policy holds its speed
        actor["mu.bias"][:] = math.atanh(float(np.clip(-mid / half, -0.9, 0.9)))
        actors.append(actor)
        critics.append(critic)
        samplers.append(np.random.default_rng(sampling))
    return ({k: np.concatenate([a[k] for a in actors]) for k in actors[0]},
            {k: np.concatenate([c[k] for c in critics]) for k in critics[0]}, samplers)


def _outcomes(steps: list, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(next scaled observations, rewards, ended, truncated), each (L, N), of one control step of every
    learner's arena (`steps[i]` None: learner i stood still and keeps `obs[i]`)."""
    count, n = obs.shape[:2]
    joined = joined_step(steps)
    if joined is not None:  # every learner stepped: its rows of one call's arrays (elementwise, same bytes)
        truncated = joined.truncated.reshape(count, n)
        return (scale_obs(joined.obs.agent_vector()).reshape(obs.shape), joined.reward.reshape(count, n),
                joined.terminated.reshape(count, n) | truncated, truncated)
    next_obs, rewards = obs.copy(), np.zeros((count, n))
    ended, truncated = np.zeros((count, n), dtype=bool), np.zeros((count, n), dtype=bool)
    live = [i for i, step in enumerate(steps) if step is not None]
    if live:  # elementwise, so scaling every learner's rows at once gives each its bytes
        next_obs[live] = scale_obs(np.stack([steps[i].obs.agent_vector() for i in live]))
        rewards[live] = np.stack([steps[i].reward for i in live])
        truncated[live] = np.stack([steps[i].truncated for i in live])
        ended[live] = np.stack([steps[i].terminated for i in live]) | truncated[live]
    return next_obs, rewards, ended, truncated


def restore_learner(learners, state: dict, index: int, extra: tuple = ()) -> None:
    """Learner `index`'s row of a stacked learner (`A2CLearners`, `held_a2c.HeldA2C`) from its `state_dict`:
    networks, RMSProp statistics (and the `extra` (params, key) tables), sampler, update count, LSTM state."""
    tables = ((learners.actor, "actor"), (learners.critic, "critic"), (learners.actor_opt.square_avg, "actor_opt"),
              (learners.critic_opt.square_avg, "critic_opt"), *extra)
    for target, key in tables:
        for name in target:
            target[name][index] = state[key][name].numpy()
    learners.samplers[index].bit_generator.state = json.loads(state["sampler"])
    learners.updates[index] = int(state["updates"])
    for mine, saved in zip(learners.state, state["lstm"], strict=True):
        mine[index] = saved.numpy()


class A2CLearners:
    """L A2C learners, learner i driving the agent's car in every world of `arenas[i]` (all arenas of one
    world count and action range), seeded `seeds[i]`. Each learner's numbers are those it computes alone."""

    def __init__(self, arenas: list[Arena], config: A2CConfig, seeds: list[int]) -> None:
        self.arenas, self.config = arenas, config
        spec = arenas[0].spec
        self.action_low, self.action_high = (spec.lead_accel_mps2 if spec.agent == "lead"
                                             else spec.follower_accel_mps2)
        self.actor, self.critic, self.samplers = _initial_learners(config, seeds, self.action_low, self.action_high)
        rms = {"alpha": config.rmsprop_alpha, "eps": config.rmsprop_eps, "momentum": config.rmsprop_momentum}
        self.actor_opt = stacked.RMSProp(self.actor, config.actor_lr, **rms)
        self.critic_opt = stacked.RMSProp(self.critic, config.critic_lr, **rms)
        self.lr_scale = 1.0  # multiplies both learning rates (a schedule sets it)
        count, n = len(arenas), arenas[0].num_worlds
        self.updates = np.zeros(count, dtype=np.int64)
        self.state = (np.zeros((count, n, config.lstm)), np.zeros((count, n, config.lstm)))
        self.obs = np.stack([scale_obs(arena.reset().agent_vector()) for arena in arenas])
        self.starts = np.ones((count, n), dtype=bool)

    def to_accel(self, x: np.ndarray) -> np.ndarray:
        """Normalised action -> acceleration in m/s^2 (see `normalised_to_accel`)."""
        return normalised_to_accel(x, self.action_low, self.action_high)

    # One rollout, then one update of each network, in the order Mnih et al. (2016) give them.
    def collect_and_update(self, step_fn: StepFn, active: np.ndarray, on_steps: list, on_resets: list) -> list[dict]:
        """One rollout of n steps in every world of every active learner's arena, then one update of each
        of their networks; inactive learners stand still. Returns each learner's metrics (None if inactive).

        `on_steps[i](step, ended, intent)` is called after each control step with learner i's `Step`, the
        bool array of worlds whose episode ended (before they restart) and the policy's intent in m/s^2
        ({"mu_mps2", "sigma_mps2"}: what the agent meant, before sampling and clipping); `on_resets[i](rows)`
        after the ended worlds restarted (either may be None)."""
        cfg, count = self.config, len(self.arenas)
        n = self.arenas[0].num_worlds
        state0 = self.state
        seqs: dict[str, list] = {k: [] for k in ("obs", "starts", "x", "reward", "ended", "tail", "mu", "var")}
        caches = []  # the actor's forward passes of the rollout, which the update reuses (`Actor.join`)
        state = state0
        for _ in range(cfg.n_steps):
            mu, var, state, cache = stacked.Actor.forward(self.actor, self.obs[None], state, self.starts[None])
            caches.append(cache)
            noise = np.stack([s.standard_normal(n) if on else np.zeros(n)
                              for s, on in zip(self.samplers, active, strict=True)])
            x = mu[0] + np.sqrt(var[0]) * noise
            accel = self.to_accel(x)  # elementwise: every learner's rows at once, each its own bytes
            steps = step_fn([accel[i] if on else None for i, on in enumerate(active)])
            next_obs, rewards, ended, truncated = _outcomes(steps, self.obs)
            tail = np.zeros((count, n))
            if truncated.any():  # the critic of every row (rows never mix), kept where the time limit hit
                tail = np.where(truncated, stacked.Critic.forward(self.critic, next_obs)[0], 0.0)
            for key, value in zip(seqs, (self.obs, self.starts, x, rewards, ended, tail, mu[0], var[0]), strict=True):
                seqs[key].append(value)
            self._report(steps, ended, mu[0], var[0], next_obs, on_steps, on_resets)
            self.obs, self.starts = next_obs, ended.copy()
        last_value = stacked.Critic.forward(self.critic, self.obs)[0]
        keep = active[:, None, None]
        self.state = (np.where(keep, state[0], state0[0]), np.where(keep, state[1], state0[1]))
        seq = {k: np.stack(v) for k, v in seqs.items()}  # (T, L, N)
        returns = n_step_returns(seq["reward"], seq["ended"], seq["tail"], last_value, cfg.gamma)
        metrics = self._update(active, seq, returns, stacked.Actor.join(caches))
        self.updates += active
        return [m if on else None for m, on in zip(metrics, active, strict=True)]

    def _report(self, steps: list, ended: np.ndarray, mu: np.ndarray, var: np.ndarray, next_obs: np.ndarray,
                on_steps: list, on_resets: list) -> None:
        """Each learner's callbacks for one control step, and the restart of its ended worlds."""
        mu_mps2 = self.to_accel(mu)
        sigma_mps2 = np.sqrt(var) * (self.action_high - self.action_low) / 2
        for i, step in enumerate(steps):
            if step is None:
                continue
            if on_steps[i] is not None:
                on_steps[i](step, ended[i], {"mu_mps2": mu_mps2[i], "sigma_mps2": sigma_mps2[i]})
            if ended[i].any():
                arena = self.arenas[i]
                rows = arena.reset_ended(ended[i])
                next_obs[i][ended[i]] = scale_obs(arena.obs.agent_vector())[ended[i]]
                if on_resets[i] is not None:
                    on_resets[i](rows)

    def _update(self, active: np.ndarray, seq: dict, returns: np.ndarray, actor_cache: dict) -> list[dict]:
        """One critic and one actor update of every active learner, each from its own loss; `actor_cache`:
        the actor's forward pass over the rollout (the actor has not changed since)."""
        cfg = self.config
        steps, count, n = returns.shape
        obs_flat = seq["obs"].transpose(1, 0, 2, 3).reshape(count, steps * n, -1)
        values_flat, cache = stacked.Critic.forward(self.critic, obs_flat)
        values = values_flat.reshape(count, steps, n).transpose(1, 0, 2)
        advantage = returns - values
        value_loss = (advantage * advantage).sum(axis=(0, 2)) / (steps * n)
        dvalue = (-2.0 * advantage / (steps * n)).transpose(1, 0, 2).reshape(count, steps * n)
        grads = stacked.Critic.backward(self.critic, cache, dvalue)
        stacked.clip_grad_norm(grads, cfg.max_grad_norm)
        self.critic_opt.step(self.critic, grads, active, self.lr_scale)

        mu, var = seq["mu"], seq["var"]
        loss, dmu, dvar = policy_loss_grads(seq["x"], mu, var, advantage, cfg.entropy_coef)
        grads = stacked.Actor.backward(self.actor, actor_cache, dmu, dvar)
        stacked.clip_grad_norm(grads, cfg.max_grad_norm)
        self.actor_opt.step(self.actor, grads, active, self.lr_scale)
        per_row = steps * n
        return [{"value_loss": float(value_loss[i]), "policy_loss": float(loss[i]),
                 "reward": float(seq["reward"][:, i].sum() / per_row),
                 "sigma": float(np.sqrt(var[:, i]).sum() / per_row), "mu": float(mu[:, i].sum() / per_row)}
                for i in range(count)]

    def actor_module(self, index: int = 0) -> nets.Actor:
        """Learner `index`'s actor as a torch `nets.Actor` (float32), to export or probe it."""
        return stacked.to_module(self.actor, index, nets.Actor(4, self.config.hidden, self.config.lstm))

    def state_dict(self, index: int = 0) -> dict:
        """Learner `index`'s networks, optimiser statistics, sampler, LSTM state and last observation for a
        checkpoint (tensors and strings only: loads with weights_only). A learner alone and in a pack
        write the same."""
        return {
            "numerics": VERSION,
            "actor": _tensors(self.actor, index), "critic": _tensors(self.critic, index),
            "actor_opt": _tensors(self.actor_opt.square_avg, index),
            "critic_opt": _tensors(self.critic_opt.square_avg, index),
            "actor_momentum": _tensors(self.actor_opt.buffer, index),
            "critic_momentum": _tensors(self.critic_opt.buffer, index),
            "sampler": json.dumps(self.samplers[index].bit_generator.state),
            "updates": int(self.updates[index]),
            "lstm": [torch.from_numpy(s[index].copy()) for s in self.state],
            "obs": torch.from_numpy(self.obs[index].copy()), "starts": torch.from_numpy(self.starts[index].copy()),
        }

    def load_state_dict(self, state: dict, index: int = 0) -> None:
        """Restore `state_dict(index)`'s output into learner `index`."""
        if state.get("numerics") != VERSION:
            raise ValueError(f"an A2C state of numerics {state.get('numerics', 'paper v1')!r}; this is {VERSION!r}")
        restore_learner(self, state, index, ((self.actor_opt.buffer, "actor_momentum"),
                                             (self.critic_opt.buffer, "critic_momentum")))
        self.obs[index], self.starts[index] = state["obs"].numpy(), state["starts"].numpy()


class A2C(A2CLearners):
    """One A2C learner driving the agent's car in every world of `arena`; it collects as any learners do
    (`alone(arena)` gives the step function)."""

    def __init__(self, arena: Arena, config: A2CConfig = A2CConfig(), seed: int = 0):
        super().__init__([arena], config, [seed])
        self.arena = arena

    def evaluate(self, seed: int, worlds: int = 8, spec=None) -> dict[str, np.ndarray]:
        """Full episodes of the greedy policy (mean action) in fresh worlds of the learner's task (or of
        `spec`), seeded by `seed`; the learner is untouched. Per episode: "min_headway_s", "collided",
        "reward_sum" and "steps" (up to and including a collision)."""
        arena = Arena(spec or self.arena.spec, worlds, seed=seed)
        obs = arena.reset()
        state = (np.zeros((1, worlds, self.config.lstm)), np.zeros((1, worlds, self.config.lstm)))
        out = {"min_headway_s": np.full(worlds, np.inf), "collided": np.zeros(worlds, bool),
               "reward_sum": np.zeros(worlds), "steps": np.zeros(worlds, np.int64)}
        running = np.ones(worlds, bool)
        for _ in range(arena.spec.episode_steps):
            mu, _, state, _ = stacked.Actor.forward(self.actor, scale_obs(obs.agent_vector())[None, None], state)
            step = arena.step(self.to_accel(mu[0, 0]))
            obs = step.obs
            out["min_headway_s"] = np.where(running, np.minimum(out["min_headway_s"], obs.headway_s),
                                            out["min_headway_s"])
            out["reward_sum"] += np.where(running, step.reward, 0.0)
            out["steps"] += running
            out["collided"] |= running & step.terminated
            running &= ~(step.terminated | step.truncated)
            if not running.any():
                break
        return out
