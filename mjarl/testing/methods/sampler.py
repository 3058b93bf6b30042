"""The cross-entropy method's sampler, ask/tell: a diagonal Gaussian refitted to the most dangerous
(lowest-scoring) of the samples it was told about. `cem`, `strong` (one per mixture component) and
`mjarl search` (`mjarl.testing.search`) all learn with it.

    sampler = CrossEntropy(mean, std, elite_fraction=0.125, min_std=0.3, refit_every=16)
    x = sampler.ask(rng, 16, low, high)     # 16 samples, clipped to [low, high]
    sampler.tell(x, scores)                 # refits once `refit_every` new samples were told
"""

from __future__ import annotations

import numpy as np


class CrossEntropy:
    """A Gaussian `mean`, `std` (per dimension). `tell` adds scored samples to its history; once
    `refit_every` new ones came, the Gaussian moves to the mean and spread of the history's elite (its
    `elite_fraction`, at least `min_elite`), by `smoothing` (1: all the way), the spread floored at `min_std`.
    `window=None` refits to the samples since the last refit (a generation) and drops them; a number keeps
    a sliding window of that many (old scores were earned against older distributions)."""

    def __init__(self, mean: np.ndarray, std: np.ndarray, *, elite_fraction: float, min_std: float,
                 refit_every: int, min_elite: int = 1, smoothing: float = 1.0, window: int | None = None) -> None:
        self.mean, self.std = np.asarray(mean, dtype=float).copy(), np.asarray(std, dtype=float).copy()
        self.elite_fraction, self.min_std, self.min_elite = elite_fraction, min_std, min_elite
        self.refit_every, self.smoothing, self.window = refit_every, smoothing, window
        self.history_x = np.zeros((0, len(self.mean)))
        self.history_score = np.zeros(0)
        self.since_refit = 0

    def ask(self, rng: np.random.Generator, n: int, low: float | None = None, high: float | None = None) -> np.ndarray:
        """`n` samples (n, dims), clipped to [low, high] if given."""
        x = rng.normal(self.mean, self.std, size=(n, len(self.mean)))
        return x if low is None else np.clip(x, low, high)

    def tell(self, x: np.ndarray, score: np.ndarray) -> bool:
        """Samples `x` (k, dims) scored `score` (k,; lower is better); True if the Gaussian was refitted."""
        self.history_x = np.concatenate([self.history_x, x])
        self.history_score = np.concatenate([self.history_score, score])
        if self.window is not None:
            self.history_x, self.history_score = self.history_x[-self.window:], self.history_score[-self.window:]
        self.since_refit += len(score)
        if self.since_refit < self.refit_every:
            return False
        self.since_refit = 0
        n_elite = max(self.min_elite, int(round(self.elite_fraction * len(self.history_score))))
        elite = self.history_x[np.argsort(self.history_score, kind="stable")[:n_elite]]
        a = self.smoothing
        if a == 1.0:
            self.mean, self.std = elite.mean(axis=0), np.maximum(elite.std(axis=0), self.min_std)
        else:
            self.mean = (1 - a) * self.mean + a * elite.mean(axis=0)
            self.std = np.maximum((1 - a) * self.std + a * elite.std(axis=0), self.min_std)
        if self.window is None:
            self.history_x, self.history_score = self.history_x[:0], self.history_score[:0]
        return True
