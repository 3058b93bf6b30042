"""The Table I actor and critic of L learners evaluated as one: every weight gets a leading learner axis
and each layer is one batched matmul (`torch.baddbmm`) over the learners, instead of L small calls.

The math is the modules' own (`mjarl.nn.nets`), written out: linear layers, ReLU-6, an LSTM cell with
PyTorch's gate order (input, forget, cell, output), tanh and softplus heads. Parameters are stacked
from, and written back to, per-learner `Actor` / `Critic` modules (`stack_from`, `write_to`), so that a
packed learner's checkpoint is the same file a learner alone writes. Results agree with the modules to
float rounding, not bit for bit (tests/test_packing.py measures the difference).
"""

from __future__ import annotations

import torch
from torch import nn

from mjarl.nn.nets import VARIANCE_FLOOR, Actor, Critic


class Stacked(nn.Module):
    """The parameters of L modules of one architecture, stacked: name -> (L, *shape), in the modules'
    `named_parameters` order (which is the order their optimisers index them by)."""

    def __init__(self, modules: list[nn.Module]) -> None:
        super().__init__()
        if not modules:
            raise ValueError("nothing to stack")
        self.names = [name for name, _ in modules[0].named_parameters()]
        self.stacked = nn.ParameterList(
            nn.Parameter(torch.stack([dict(m.named_parameters())[name].detach() for m in modules]))
            for name in self.names
        )
        self.count = len(modules)
        self._index = {name: i for i, name in enumerate(self.names)}

    def p(self, name: str) -> torch.Tensor:
        """The stacked parameter `name`, (L, *shape)."""
        return self.stacked[self._index[name]]

    @torch.no_grad()
    def stack_from(self, modules: list[nn.Module]) -> None:
        """Copy the modules' parameters in (after a learner loaded a checkpoint)."""
        for param, name in zip(self.stacked, self.names, strict=True):
            param.copy_(torch.stack([dict(m.named_parameters())[name] for m in modules]))

    @torch.no_grad()
    def write_to(self, index: int, module: nn.Module) -> None:
        """Copy learner `index`'s parameters into `module` (before it writes a checkpoint)."""
        for param, name in zip(self.stacked, self.names, strict=True):
            dict(module.named_parameters())[name].copy_(param[index])


def linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """x (L, m, in), weight (L, out, in), bias (L, out) -> (L, m, out)."""
    return torch.baddbmm(bias[:, None, :], x, weight.transpose(1, 2))


class StackedActor(Stacked):
    """L `Actor`s: obs (T, L, N, 4) -> mu (T, L, N), var (T, L, N), state (h, c) each (L, N, lstm)."""

    def __init__(self, actors: list[Actor]) -> None:
        super().__init__(actors)
        self.lstm_size = actors[0].lstm_size

    def initial_state(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        zeros = torch.zeros(self.count, n, self.lstm_size)
        return zeros, zeros.clone()

    def forward(self, obs: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor], starts: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        steps, count, n, _ = obs.shape
        x = obs.transpose(0, 1).reshape(count, steps * n, -1)  # (L, T N, obs)
        for layer in (0, 2, 4):
            x = torch.clamp(linear(x, self.p(f"body.{layer}.weight"), self.p(f"body.{layer}.bias")), 0.0, 6.0)
        gates_x = linear(x, self.p("lstm.weight_ih_l0"), self.p("lstm.bias_ih_l0")).view(count, steps, n, -1)
        w_hh, b_hh = self.p("lstm.weight_hh_l0"), self.p("lstm.bias_hh_l0")
        h, c = state
        outputs = []
        for t in range(steps):
            if starts is not None:
                keep = (~starts[t]).to(obs.dtype)[..., None]
                h, c = h * keep, c * keep
            gates = gates_x[:, t] + linear(h, w_hh, b_hh)
            i, f, g, o = gates.chunk(4, dim=-1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
            outputs.append(h)
        y = torch.stack(outputs, dim=1).reshape(count, steps * n, -1)
        mu = torch.tanh(linear(y, self.p("mu.weight"), self.p("mu.bias")))
        var = nn.functional.softplus(linear(y, self.p("var.weight"), self.p("var.bias"))) + VARIANCE_FLOOR
        unstack = lambda v: v.view(count, steps, n).transpose(0, 1)  # noqa: E731
        return unstack(mu), unstack(var), (h, c)


class StackedCritic(Stacked):
    """L `Critic`s: obs (..., L, N, 4) -> values (..., L, N)."""

    def __init__(self, critics: list[Critic]) -> None:
        super().__init__(critics)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        lead_shape = obs.shape[:-3]
        count, n = obs.shape[-3], obs.shape[-2]
        x = obs.reshape(-1, count, n, obs.shape[-1]).transpose(0, 1).reshape(count, -1, obs.shape[-1])
        for layer in (0, 2):
            x = torch.clamp(linear(x, self.p(f"net.{layer}.weight"), self.p(f"net.{layer}.bias")), 0.0, 6.0)
        value = linear(x, self.p("net.4.weight"), self.p("net.4.bias"))  # (L, T N, 1)
        return value.view(count, -1, n).transpose(0, 1).reshape(*lead_shape, count, n)
