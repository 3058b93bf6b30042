"""L `A2C` learners, one per arena of an `ArenaPack`, trained in lockstep with stacked networks.

Each learner is a real `A2C` (built, seeded and initialised as a run alone builds it) whose networks and
RMSProp state are stacked into one `StackedActor` / `StackedCritic` and one optimiser over the stacked
parameters. A step of the pack is then one network call for all learners and one physics call for all
worlds; an update is one backward pass whose loss is the sum of the learners' losses (each learner's
gradient is its own: the parameters are disjoint). RMSProp acts element by element, so one optimiser
over stacked tensors is L optimisers. Each learner keeps its own sampler, so its exploration noise is the
noise it would draw alone; what differs from a learner alone is float rounding in the batched matmuls
(measured in docs/performance.md).

`write_back(i)` copies learner i's stacked state into its `A2C`, whose `state_dict` is then the one a
run alone checkpoints: a run packed resumes alone and the other way round.
"""

from __future__ import annotations

import numpy as np
import torch

from mjarl.episodes.arena import ArenaPack
from mjarl.errors import ConfigError
from mjarl.learn.a2c import A2C, A2CConfig, n_step_returns, policy_loss
from mjarl.nn.nets import scale_obs
from mjarl.nn.stacked import StackedActor, StackedCritic

LSTMState = tuple[torch.Tensor, torch.Tensor]


class PackedA2C:
    """The learners of one `ArenaPack` (one `A2C` per arena, seeds `seeds`), all with `config`."""

    def __init__(self, pack: ArenaPack, config: A2CConfig, seeds: list[int]) -> None:
        counts = {arena.num_worlds for arena in pack.arenas}
        limits = {(arena.spec.agent, arena.spec.lead_accel_mps2, arena.spec.follower_accel_mps2)
                  for arena in pack.arenas}
        if len(counts) > 1 or len(limits) > 1:
            raise ConfigError("packed A2C learners need the same world count and action range in every arena, "
                              f"got worlds {sorted(counts)} and agents/ranges {sorted(limits)}")
        self.pack, self.config = pack, config
        self.learners = [A2C(arena, config, seed=seed) for arena, seed in zip(pack.arenas, seeds, strict=True)]
        self.actor = StackedActor([a.actor for a in self.learners])
        self.critic = StackedCritic([a.critic for a in self.learners])
        rms = {"eps": config.rmsprop_eps, "alpha": config.rmsprop_alpha, "momentum": config.rmsprop_momentum}
        self.actor_opt = torch.optim.RMSprop(self.actor.parameters(), lr=config.actor_lr, **rms)
        self.critic_opt = torch.optim.RMSprop(self.critic.parameters(), lr=config.critic_lr, **rms)
        self.restack()

    # --- the stacked state and the learners' own -------------------------------------------------------
    def restack(self) -> None:
        """Stack every learner's networks, optimiser state, LSTM state and last observation."""
        learners = self.learners
        self.actor.stack_from([a.actor for a in learners])
        self.critic.stack_from([a.critic for a in learners])
        for stacked_opt, stacked, name in ((self.actor_opt, self.actor, "actor_opt"),
                                           (self.critic_opt, self.critic, "critic_opt")):
            states = [getattr(a, name).state_dict()["state"] for a in learners]
            for index, param in enumerate(stacked.parameters()):
                if all(index in s for s in states):
                    stacked_opt.state[param] = {
                        "step": torch.tensor(0.0),  # RMSProp without centring or momentum never reads it
                        "square_avg": torch.stack([s[index]["square_avg"] for s in states]).clone(),
                    }
                else:
                    stacked_opt.state.pop(param, None)
        self.steps = np.array([_opt_steps(a.actor_opt) for a in learners])
        self.state = (torch.cat([a.state[0] for a in learners]), torch.cat([a.state[1] for a in learners]))
        self.obs = torch.stack([a.obs for a in learners])
        self.starts = torch.stack([a.starts for a in learners])

    def write_back(self, index: int) -> A2C:
        """Learner `index` as an `A2C` holding its current stacked state (for its checkpoint)."""
        learner = self.learners[index]
        self.actor.write_to(index, learner.actor)
        self.critic.write_to(index, learner.critic)
        for stacked_opt, stacked, opt in ((self.actor_opt, self.actor, learner.actor_opt),
                                          (self.critic_opt, self.critic, learner.critic_opt)):
            saved = opt.state_dict()
            saved["state"] = {
                i: {"step": torch.tensor(float(self.steps[index])),
                    "square_avg": stacked_opt.state[param]["square_avg"][index].clone()}
                for i, param in enumerate(stacked.parameters()) if param in stacked_opt.state
            }
            opt.load_state_dict(saved)
        learner.state = (self.state[0][index:index + 1].clone(), self.state[1][index:index + 1].clone())
        learner.obs, learner.starts = self.obs[index].clone(), self.starts[index].clone()
        return learner

    # --- one rollout and one update of every learner ----------------------------------------------------
    def collect_and_update(self, on_steps: list, on_resets: list) -> None:
        """As `A2C.collect_and_update`, for every active arena of the pack at once; `on_steps[i]` and
        `on_resets[i]` are learner i's callbacks (or None). Inactive arenas' learners stand still."""
        active = self.pack.active.copy()
        state0 = (self.state[0].detach(), self.state[1].detach())
        rollout, state = self._rollout(state0, active, on_steps, on_resets)
        keep = torch.from_numpy(active)[:, None, None]
        self.state = (torch.where(keep, state[0], state0[0]), torch.where(keep, state[1], state0[1]))
        self._update(state0, active, *rollout)
        self.steps += active

    def _rollout(self, state0: LSTMState, active: np.ndarray, on_steps: list, on_resets: list
                 ) -> tuple[tuple[torch.Tensor, ...], LSTMState]:
        """n control steps of every active arena; returns the stacked sequences and the final LSTM state."""
        cfg, arenas, learners = self.config, self.pack.arenas, self.learners
        count, n = len(arenas), arenas[0].num_worlds
        obs_seq, start_seq, x_seq, rew_seq, ended_seq, tail_seq = [], [], [], [], [], []
        with torch.no_grad():
            state = state0
            for _ in range(cfg.n_steps):
                mu, var, state = self.actor(self.obs[None], state, self.starts[None])
                noise = torch.stack([torch.randn(n, generator=a.sampler) if on else torch.zeros(n)
                                     for a, on in zip(learners, active, strict=True)])
                x = mu[0] + var[0].sqrt() * noise
                accel = learners[0].to_accel(x.numpy().astype(np.float64))
                steps = self.pack.step([accel[i] for i in range(count)])
                next_obs, rewards = self.obs.clone(), torch.zeros(count, n)
                ended, truncated = torch.zeros(count, n, dtype=torch.bool), torch.zeros(count, n, dtype=torch.bool)
                for i, step in enumerate(steps):
                    if step is not None:
                        next_obs[i] = scale_obs(torch.from_numpy(step.obs.agent_vector()))
                        rewards[i] = torch.from_numpy(step.reward).float()
                        ended[i] = torch.from_numpy(step.terminated | step.truncated)
                        truncated[i] = torch.from_numpy(step.truncated)
                tail = torch.where(truncated, self.critic(next_obs), 0.0) if truncated.any() else torch.zeros(count, n)
                obs_seq.append(self.obs)
                start_seq.append(self.starts)
                x_seq.append(x)
                rew_seq.append(rewards)
                ended_seq.append(ended)
                tail_seq.append(tail)
                self._report(steps, ended, mu, var, next_obs, on_steps, on_resets)
                self.obs, self.starts = next_obs, ended.clone()
            last_value = self.critic(self.obs)
            returns = n_step_returns(torch.stack(rew_seq), torch.stack(ended_seq), torch.stack(tail_seq), last_value,
                                     cfg.gamma)
        return (torch.stack(obs_seq), torch.stack(start_seq), torch.stack(x_seq), returns), state

    def _report(self, steps: list, ended: torch.Tensor, mu: torch.Tensor, var: torch.Tensor, next_obs: torch.Tensor,
                on_steps: list, on_resets: list) -> None:
        """Each learner's callbacks for one control step, and the restart of its ended worlds."""
        first = self.learners[0]
        mu_mps2 = first.to_accel(mu[0].numpy().astype(np.float64))
        sigma_mps2 = var[0].sqrt().numpy() * (first.action_high - first.action_low) / 2
        for i, step in enumerate(steps):
            if step is None:
                continue
            done = ended[i].numpy()
            if on_steps[i] is not None:
                on_steps[i](step, done, {"mu_mps2": mu_mps2[i], "sigma_mps2": sigma_mps2[i]})
            if done.any():
                arena = self.pack.arenas[i]
                rows = arena.reset_ended(done)
                next_obs[i][ended[i]] = scale_obs(torch.from_numpy(arena.obs.agent_vector()))[ended[i]]
                if on_resets[i] is not None:
                    on_resets[i](rows)

    def _update(self, state0: LSTMState, active: np.ndarray, obs_t: torch.Tensor, starts_t: torch.Tensor,
                x_t: torch.Tensor, returns: torch.Tensor) -> None:
        """One critic and one actor update of every active learner (each its own loss, summed)."""
        cfg = self.config
        weight = torch.from_numpy(active.astype(np.float32))  # inactive learners get no gradient
        values = self.critic(obs_t)
        per_learner = ((returns - values) ** 2).mean(dim=(0, 2))  # value_loss of each learner
        self.critic_opt.zero_grad()
        (per_learner * weight).sum().backward()
        self._clip(self.critic)
        self._step(self.critic_opt, self.critic, active)

        mu, var, _ = self.actor(obs_t, state0, starts_t)
        advantage = returns - values.detach()
        losses = torch.stack([policy_loss(x_t[:, i], mu[:, i], var[:, i], advantage[:, i], cfg.entropy_coef)
                              for i in range(len(self.learners))])
        self.actor_opt.zero_grad()
        (losses * weight).sum().backward()
        self._clip(self.actor)
        self._step(self.actor_opt, self.actor, active)

    def _clip(self, stacked: torch.nn.Module) -> None:
        """Each learner's gradient norm clipped to max_grad_norm, as `clip_grad_norm_` does alone."""
        limit = self.config.max_grad_norm
        if limit <= 0:
            return
        grads = [p.grad for p in stacked.parameters() if p.grad is not None]
        norms = torch.stack([g.flatten(1).norm(dim=1) for g in grads]).norm(dim=0)  # (L,)
        scale = torch.clamp(limit / (norms + 1e-6), max=1.0)
        for g in grads:
            g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))

    @staticmethod
    def _step(opt: torch.optim.Optimizer, stacked: torch.nn.Module, active: np.ndarray) -> None:
        """One RMSProp step, leaving the parameters and statistics of inactive learners as they were."""
        if active.all():
            opt.step()
            return
        frozen = ~torch.from_numpy(active)
        saved = [(p.detach().clone(), opt.state.get(p, {}).get("square_avg")) for p in stacked.parameters()]
        saved = [(p, None if s is None else s.clone()) for p, s in saved]
        opt.step()
        with torch.no_grad():
            for param, (before, square_avg) in zip(stacked.parameters(), saved, strict=True):
                param[frozen] = before[frozen]
                if square_avg is not None:
                    opt.state[param]["square_avg"][frozen] = square_avg[frozen]
                elif frozen.any():
                    opt.state[param]["square_avg"][frozen] = 0.0


def _opt_steps(opt: torch.optim.Optimizer) -> int:
    """How many steps an optimiser has taken (0 before its first)."""
    steps = [float(s["step"]) for s in opt.state_dict()["state"].values()]
    return int(max(steps)) if steps else 0
