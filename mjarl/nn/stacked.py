"""The Table I actor and critic of L learners at once, in float64 numpy with hand-written gradients.

Every parameter carries a leading learner axis, so L learners (a pack) are one call per layer; a learner
alone is L = 1, and its numbers are the same bytes either way: each layer is `mjarl.nn.exact.linear`,
whose rows and learners never mix, and every activation is an `exact` function. That also makes the
paper's A2C give the same bytes on every x86-64 machine (torch's matrix kernels, random normals and
activations are chosen per CPU and per batch shape).

The math is `mjarl.nn.nets`' modules' own, written out: ReLU-6 layers, an LSTM with PyTorch's gate
order (input, forget, cell, output) and both of its biases, a tanh mean head and a softplus variance
head (+ VARIANCE_FLOOR). Parameters are named and shaped as those modules' `state_dict` entries
(`from_modules`, `to_module`), so weights move between the two: a trained actor exports as a
`nets.Actor`. Initial weights follow torch's default distributions, drawn by numpy (`initial_params`).
tests/test_stacked.py checks the forward pass against the torch modules and every gradient against
autograd, and a learner packed against the same learner alone, bit for bit.
"""

from __future__ import annotations

import numpy as np
import torch

from mjarl.nn import exact
from mjarl.nn.nets import VARIANCE_FLOOR

Params = dict[str, np.ndarray]
ACTOR_LAYERS = ("body.0", "body.2", "body.4")
CRITIC_LAYERS = ("net.0", "net.2")


def initial_params(template: torch.nn.Module, rng: np.random.Generator) -> Params:
    """Fresh parameters for a module of `template`'s architecture (L = 1), drawn from torch's default
    distributions (U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for linear layers, U(-1/sqrt(H), 1/sqrt(H)) for an
    LSTM of H units) but by a numpy generator: torch's own uniform sampler is compiled per CPU capability."""
    shapes = {name: tuple(p.shape) for name, p in template.named_parameters()}
    params: Params = {}
    for name, shape in shapes.items():
        if name.startswith("lstm."):
            fan_in = shapes["lstm.weight_hh_l0"][1]
        else:
            fan_in = shapes[name.rsplit(".", 1)[0] + ".weight"][1]
        bound = 1.0 / np.sqrt(fan_in)
        params[name] = rng.uniform(-bound, bound, size=(1, *shape))
    return params


def from_modules(modules: list[torch.nn.Module]) -> Params:
    """The modules' parameters stacked along a new leading learner axis, as float64."""
    names = [name for name, _ in modules[0].named_parameters()]
    return {name: np.stack([dict(m.named_parameters())[name].detach().numpy().astype(np.float64) for m in modules])
            for name in names}


@torch.no_grad()
def to_module(params: Params, index: int, module: torch.nn.Module) -> torch.nn.Module:
    """Learner `index`'s parameters copied into `module` (float32, as the modules hold them)."""
    for name, param in module.named_parameters():
        param.copy_(torch.from_numpy(params[name][index]))
    return module


def _relu6(z: np.ndarray) -> np.ndarray:
    return np.clip(z, 0.0, 6.0)


def _relu6_grad(z: np.ndarray) -> np.ndarray:
    """torch.clamp's gradient mask: 1 where 0 <= z <= 6."""
    return ((z >= 0.0) & (z <= 6.0)).astype(np.float64)


def _relu6_stack(p: Params, layers: tuple[str, ...], x: np.ndarray, cache: dict) -> np.ndarray:
    """ReLU-6 layers `layers` on x; their inputs and pre-activations go to cache["inputs"], cache["pre"]."""
    for layer in layers:
        cache["inputs"].append(x)
        z = exact.linear(x, p[f"{layer}.weight"], p[f"{layer}.bias"])
        cache["pre"].append(z)
        x = _relu6(z)
    return x


def _dense_backward(grads: Params, p: Params, layer: str, x: np.ndarray, dz: np.ndarray) -> np.ndarray:
    """Accumulate a linear layer's weight and bias gradients; return the gradient of its input x."""
    grads[f"{layer}.weight"] = exact.matmul_weight(dz, x)
    grads[f"{layer}.bias"] = exact.rows_sum(dz)
    return exact.matmul_in(dz, p[f"{layer}.weight"])


class Critic:
    """L Table I critics: scaled obs (L, R, 4) -> values (L, R)."""

    @staticmethod
    def forward(p: Params, x: np.ndarray) -> tuple[np.ndarray, dict]:
        """Values and what `backward` needs."""
        cache: dict = {"inputs": [], "pre": []}
        x = _relu6_stack(p, CRITIC_LAYERS, x, cache)
        cache["last"] = x
        return exact.linear(x, p["net.4.weight"], p["net.4.bias"])[..., 0], cache

    @staticmethod
    def backward(p: Params, cache: dict, dvalue: np.ndarray) -> Params:
        """Parameter gradients for the loss gradient `dvalue` (L, R)."""
        grads: Params = {}
        dx = _dense_backward(grads, p, "net.4", cache["last"], dvalue[..., None])
        for layer, x, z in zip(reversed(CRITIC_LAYERS), reversed(cache["inputs"]), reversed(cache["pre"]), strict=True):
            dx = _dense_backward(grads, p, layer, x, dx * _relu6_grad(z))
        return grads


class Actor:
    """L Table I actors over T steps of N worlds: scaled obs (T, L, N, 4), LSTM state (h, c) each
    (L, N, H), `starts` (T, L, N) marking where an episode starts (the state is zeroed there) ->
    mu (T, L, N) in [-1, 1], var (T, L, N), the final state and the cache for `backward`."""

    @staticmethod
    def forward(p: Params, obs: np.ndarray, state: tuple[np.ndarray, np.ndarray],
                starts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, tuple, dict]:
        steps, count, n, _ = obs.shape
        x = obs.transpose(1, 0, 2, 3).reshape(count, steps * n, -1)
        cache: dict = {"inputs": [], "pre": [], "shape": (steps, count, n)}
        x = _relu6_stack(p, ACTOR_LAYERS, x, cache)
        cache["lstm_in"] = x
        gates_x = exact.linear(x, p["lstm.weight_ih_l0"], p["lstm.bias_ih_l0"]).reshape(count, steps, n, -1)
        h, c = state
        size = h.shape[-1]
        keeps, h_prev, c_prev, acts, cells = [], [], [], [], []
        for t in range(steps):
            keep = np.ones((count, n, 1)) if starts is None else (~starts[t]).astype(np.float64)[..., None]
            h, c = h * keep, c * keep
            gates = gates_x[:, t] + exact.linear(h, p["lstm.weight_hh_l0"], p["lstm.bias_hh_l0"])
            i, f, g, o = exact.lstm_gates(gates)
            keeps.append(keep)
            h_prev.append(h)
            c_prev.append(c)
            c = f * c + i * g
            tc = exact.tanh(c)
            h = o * tc
            acts.append((i, f, g, o))
            cells.append(tc)
        cache.update(keeps=keeps, h_prev=h_prev, c_prev=c_prev, acts=acts, cells=cells)
        y = np.stack([a[3] * tc for a, tc in zip(acts, cells, strict=True)], axis=1).reshape(count, steps * n, size)
        cache["y"] = y
        mu = exact.tanh(exact.linear(y, p["mu.weight"], p["mu.bias"])[..., 0])
        z_var = exact.linear(y, p["var.weight"], p["var.bias"])[..., 0]
        var = exact.softplus(z_var) + VARIANCE_FLOOR
        cache.update(mu=mu, z_var=z_var)

        def unstack(v: np.ndarray) -> np.ndarray:
            return v.reshape(count, steps, n).transpose(1, 0, 2)

        return unstack(mu), unstack(var), (h, c), cache

    @staticmethod
    def join(caches: list[dict]) -> dict:
        """The cache `forward` returns for a whole sequence, from the caches of its steps run one at a time
        (a rollout's): rows and steps never mix in `forward`, so it is the same bytes, and an update can
        reuse the rollout's forward passes instead of running them again."""
        _, count, n = caches[0]["shape"]

        def rows(values: list[np.ndarray]) -> np.ndarray:
            return np.concatenate(values, axis=1)  # (L, T*N, ...): step-major, as `forward` orders rows

        layers = range(len(caches[0]["inputs"]))
        return {"inputs": [rows([c["inputs"][k] for c in caches]) for k in layers],
                "pre": [rows([c["pre"][k] for c in caches]) for k in layers],
                "shape": (len(caches), count, n),
                **{key: rows([c[key] for c in caches]) for key in ("lstm_in", "y", "mu", "z_var")},
                **{key: [v for c in caches for v in c[key]] for key in ("keeps", "h_prev", "c_prev", "acts", "cells")}}

    @staticmethod
    def backward(p: Params, cache: dict, dmu: np.ndarray, dvar: np.ndarray) -> Params:
        """Parameter gradients for loss gradients `dmu`, `dvar` (T, L, N); the initial state is a constant."""
        steps, count, n = cache["shape"]

        def stack(v: np.ndarray) -> np.ndarray:
            return v.transpose(1, 0, 2).reshape(count, steps * n)

        grads: Params = {}
        dz_mu = stack(dmu) * (1.0 - cache["mu"] * cache["mu"])
        dz_var = stack(dvar) * np.where(cache["z_var"] > exact.SOFTPLUS_THRESHOLD, 1.0, exact.sigmoid(cache["z_var"]))
        dy = (_dense_backward(grads, p, "mu", cache["y"], dz_mu[..., None])
              + _dense_backward(grads, p, "var", cache["y"], dz_var[..., None]))
        size = dy.shape[-1]
        dy = dy.reshape(count, steps, n, size)
        w_hh = p["lstm.weight_hh_l0"]
        dh_next, dc_next = np.zeros((count, n, size)), np.zeros((count, n, size))
        dgates = [None] * steps
        for t in range(steps - 1, -1, -1):
            i, f, g, o = cache["acts"][t]
            tc = cache["cells"][t]
            dh = dy[:, t] + dh_next
            do = dh * tc
            dc = dc_next + dh * o * (1.0 - tc * tc)
            di, df, dg = dc * g, dc * cache["c_prev"][t], dc * i
            dgate = np.concatenate([di * i * (1.0 - i), df * f * (1.0 - f), dg * (1.0 - g * g), do * o * (1.0 - o)],
                                   axis=-1)
            dgates[t] = dgate
            keep = cache["keeps"][t]
            dh_next = exact.matmul_in(dgate, w_hh) * keep
            dc_next = dc * f * keep
        dgate_all = np.stack(dgates, axis=1).reshape(count, steps * n, 4 * size)
        h_prev_all = np.stack(cache["h_prev"], axis=1).reshape(count, steps * n, size)
        grads["lstm.weight_hh_l0"] = exact.matmul_weight(dgate_all, h_prev_all)
        grads["lstm.bias_hh_l0"] = exact.rows_sum(dgate_all)
        grads["lstm.weight_ih_l0"] = exact.matmul_weight(dgate_all, cache["lstm_in"])
        grads["lstm.bias_ih_l0"] = exact.rows_sum(dgate_all)
        dx = exact.matmul_in(dgate_all, p["lstm.weight_ih_l0"])
        for layer, x, z in zip(reversed(ACTOR_LAYERS), reversed(cache["inputs"]), reversed(cache["pre"]), strict=True):
            dx = _dense_backward(grads, p, layer, x, dx * _relu6_grad(z))
        return grads


class RMSProp:
    """torch.optim.RMSprop without centring, element by element for L stacked learners: s <- alpha s +
    (1 - alpha) g^2; theta <- theta - lr g / (sqrt(s) + eps), or with momentum m a buffer b <- m b +
    g / (sqrt(s) + eps) and theta <- theta - lr b. Only `active` learners move."""

    def __init__(self, params: Params, lr: float, alpha: float, eps: float, momentum: float = 0.0) -> None:
        self.lr, self.alpha, self.eps, self.momentum = lr, alpha, eps, momentum
        self.square_avg = {k: np.zeros_like(v) for k, v in params.items()}
        self.buffer = {k: np.zeros_like(v) for k, v in params.items()} if momentum else {}

    def step(self, params: Params, grads: Params, active: np.ndarray, lr_scale: float | np.ndarray = 1.0) -> None:
        """One update of every active learner (`active`, (L,) bool); `lr_scale` multiplies lr (a schedule)."""
        lr = self.lr * np.broadcast_to(np.asarray(lr_scale, dtype=np.float64), active.shape)
        for name, g in grads.items():
            mask = active.reshape(-1, *([1] * (g.ndim - 1)))
            square_avg = self.square_avg[name] * self.alpha + (1.0 - self.alpha) * (g * g)
            direction = g / (np.sqrt(square_avg) + self.eps)
            if self.momentum:
                direction = self.buffer[name] * self.momentum + direction
                self.buffer[name] = np.where(mask, direction, self.buffer[name])
            new = params[name] - lr.reshape(mask.shape) * direction
            self.square_avg[name] = np.where(mask, square_avg, self.square_avg[name])
            params[name] = np.where(mask, new, params[name])


def clip_grad_norm(grads: Params, limit: float) -> None:
    """Scale each learner's gradient (over all its parameters) to norm <= limit, as clip_grad_norm_ does."""
    if limit <= 0:
        return
    count = next(iter(grads.values())).shape[0]
    total = np.zeros(count)
    for g in grads.values():
        total = total + (g * g).reshape(count, -1).sum(axis=1)
    scale = np.minimum(limit / (np.sqrt(total) + 1e-6), 1.0)
    for name, g in grads.items():
        grads[name] = g * scale.reshape(-1, *([1] * (g.ndim - 1)))
