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


def sluggish():
    """A headway follower that brakes at most 1.5 m/s^2: an adversary that learns to brake hard wins."""
    from mjarl.agents.controllers import ReferenceFollower

    return ReferenceFollower(gap_gain_per_s2=0.05, speed_gain_per_s=0.3, emergency_brake=False, max_brake_mps2=1.5,
                             name="sluggish")


class Accelerator:
    """Accelerates at 1 m/s^2 whatever it sees: RSS's textbook at-fault rear car."""

    name = "accelerator"

    def reset(self, rows, rngs):
        pass

    def act(self, obs):
        return np.ones(len(obs.gap_m))


def accelerator():
    return Accelerator()


class Raiser:
    """Drives like the coaster, then raises inside act() after 2 s: a follower with a bug."""

    name = "raiser"

    def __init__(self):
        self.calls = 0

    def reset(self, rows, rngs):
        pass

    def act(self, obs):
        self.calls += 1
        if self.calls > 50:
            raise RuntimeError("division by zero in my controller")
        return np.zeros(len(obs.gap_m))


def raiser():
    return Raiser()


class NaNInOddWorlds:
    """Returns NaN in the odd worlds once t_h is below 2.5 s (always, at a 2 s start), coasts in the even ones."""

    name = "nan_in_odd_worlds"

    def reset(self, rows, rngs):
        pass

    def act(self, obs):
        out = np.zeros(len(obs.gap_m))
        out[1::2] = np.where(obs.headway_s[1::2] < 2.5, np.nan, 0.0)
        return out


def nan_in_odd_worlds():
    return NaNInOddWorlds()


class FloorIt:
    """Asks for 1e9 m/s^2 in every world at every step: the task's follower limit (3 m/s^2) clips it."""

    name = "floor_it"

    def reset(self, rows, rngs):
        pass

    def act(self, obs):
        return np.full(len(obs.gap_m), 1e9)


def floor_it():
    return FloorIt()


def weak_mlp_module():
    """A small torch MLP follower on [v_f, a_f, v_rel, t_h] with a crashable flaw: a 1.5 s headway
    controller whose commands saturate at +-1 m/s^2 (it brakes weakly), plus 28 hidden units of seeded noise that
    make its float32 sums long enough for torch's kernels to round differently by batch shape."""
    import torch

    g = torch.Generator().manual_seed(7)
    hidden = 32
    first, second = torch.nn.Linear(4, hidden), torch.nn.Linear(hidden, 1)
    with torch.no_grad():
        first.weight.copy_(0.1 * torch.randn(hidden, 4, generator=g))
        first.bias.copy_(0.1 * torch.randn(hidden, generator=g))
        second.weight.copy_(0.01 * torch.randn(1, hidden, generator=g))
        second.bias.zero_()
        # units 0-3: the positive and negative parts of t_h - 1.5 s and of v_rel
        first.weight[:4] = torch.tensor([[0, 0, 0, 1.0], [0, 0, 0, -1.0], [0, 0, 1.0, 0], [0, 0, -1.0, 0]])
        first.bias[:4] = torch.tensor([-1.5, 1.5, 0.0, 0.0])
        second.weight[0, :4] = torch.tensor([0.5, -0.5, 0.3, -0.3])

    class WeakMlp(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.first, self.second = first, second

        def forward(self, x):
            out = self.second(torch.relu(self.first(x)))
            return torch.tanh(out)

    return WeakMlp().eval()


def save_weak_mlp(path):
    """`weak_mlp_module` traced with torch.jit and saved at `path` (a TorchScript follower file)."""
    import torch

    torch.jit.trace(weak_mlp_module(), torch.zeros(16, 4)).save(str(path))
    return path


class WeakMlpFollower:
    """`weak_mlp_module` in eager torch behind `module:factory`: a user model that is not numpy."""

    name = "weak_mlp"

    def __init__(self):
        self.module = weak_mlp_module()

    def reset(self, rows, rngs):
        pass

    def act(self, obs):
        import torch

        with torch.no_grad():
            return self.module(torch.from_numpy(obs.agent_vector())).numpy().astype(np.float64)


def weak_mlp():
    return WeakMlpFollower()


class DelayedBraker:
    """Holds its speed until it sees the lead brake (the lead's achieved acceleration below -0.01 m/s^2),
    then, `delay_s` after the lead's brake onset, brakes at a fixed `brake_mps2` for good: a pure reaction
    delay and a braking cap, whose mildest crashing constant-deceleration lead is known in closed form
    (tests/test_minimize.py)."""

    name = "delayed_braker"

    def __init__(self, delay_s=1.5, brake_mps2=3.0, dt_s=0.04):
        self.steps = int(round(delay_s / dt_s))
        self.brake_mps2 = float(brake_mps2)
        self.calls = np.zeros(0, dtype=np.int64)
        self.onset = np.zeros(0, dtype=np.int64)  # 1-based control step of the lead's first braking; 0: none yet

    def reset(self, rows, rngs):
        rows = np.asarray(rows, dtype=np.int64)
        size = int(rows.max()) + 1 if len(rows) else 0
        if size > len(self.calls):
            self.calls = np.r_[self.calls, np.zeros(size - len(self.calls), dtype=np.int64)]
            self.onset = np.r_[self.onset, np.zeros(size - len(self.onset), dtype=np.int64)]
        self.calls[rows] = 0
        self.onset[rows] = 0

    def act(self, obs):
        n = len(obs.gap_m)
        self.calls[:n] += 1  # this call commands control step `calls`; obs is after step `calls` - 1
        seen = (self.onset[:n] == 0) & (self.calls[:n] > 1) & (obs.lead_accel_mps2 < -0.01)
        self.onset[:n][seen] = self.calls[:n][seen] - 1
        braking = (self.onset[:n] > 0) & (self.calls[:n] - self.onset[:n] >= self.steps)
        return np.where(braking, -self.brake_mps2, 0.0)


def delayed_braker(delay_s=1.5, brake_mps2=3.0):
    return DelayedBraker(delay_s, brake_mps2)


def broken_factory(**kwargs):
    """A factory that raises while it builds its follower (a bad checkpoint, a missing dependency)."""
    raise RuntimeError(f"cannot build the model from {sorted(kwargs)}")


def rare_crasher():
    """The rate validation's follower (docs/rates.md): the weak headway law without an emergency brake,
    braking at most 1 m/s^2, so a naturalistic lead's longer hard brakes (a few per thousand minutes) make
    it collide: rare enough for importance sampling to matter, common enough for plain Monte Carlo to
    count."""
    from mjarl.agents.controllers import ReferenceFollower

    return ReferenceFollower(gap_gain_per_s2=0.05, speed_gain_per_s=0.3, emergency_brake=False, max_brake_mps2=1.0,
                             name="rare_crasher")
