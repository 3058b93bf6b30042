"""The statistics of `mjarl rate`: a collision probability per episode from plain Monte Carlo (Wilson
interval) or from importance-sampled episodes (normal interval on the weighted mean), the effective
sample sizes, the warnings when weights degenerate, and the episodes each estimator needs for a target
relative error. Pure numpy and scipy, no simulation: tests/test_rates.py checks it against closed forms.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import stats

Z95 = float(stats.norm.ppf(0.975))
"""The normal quantile of a two-sided 95 % interval (1.96)."""
MIN_EFFECTIVE_HITS = 10.0
"""Fewer effective collisions than this (Kish's ESS of the collision episodes' weights) and the normal
interval of an importance-sampling estimate is not to be trusted: a warning says so."""
MAX_TOP_SHARE = 0.5
"""A single episode carrying more than this share of the estimate is a degenerate weight: a warning."""


def wilson(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a proportion `successes` / `n` (scipy's `binomtest`); (0, 1) for n = 0."""
    if n <= 0:
        return (0.0, 1.0)
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def proportion(successes: int, n: int) -> dict:
    """A proportion with its 95 % Wilson interval and its n: what the report and `mjarl power` print."""
    low, high = wilson(successes, n)
    return {"k": int(successes), "n": int(n), "p": successes / n if n else None, "ci95": [low, high]}


def format_proportion(successes: int, n: int) -> str:
    """`k / n (p %, 95 % CI lo-hi %)` in one cell."""
    if n <= 0:
        return f"{successes} / 0"
    low, high = wilson(successes, n)
    return f"{successes} / {n} ({100 * successes / n:.0f} %, 95 % CI {100 * low:.0f}-{100 * high:.0f} %)"


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A collision probability per episode, as one estimator found it."""

    estimator: str
    """"mc" (plain Monte Carlo) or "is" (importance sampling)."""
    episodes: int
    """Episodes simulated for this estimate (the proposal's fit not counted; see `fit_episodes`)."""
    collisions: int
    """Episodes that ended in a collision."""
    p: float
    """Estimated probability that an episode ends in a collision."""
    ci95: tuple[float, float]
    """Its 95 % interval: Wilson for "mc", normal on the weighted mean for "is" (clipped at 0)."""
    relative_variance: float
    """Variance of one episode's contribution over p^2: the episodes needed for a relative standard error
    e are relative_variance / e^2 (inf where nothing collided)."""
    ess: float
    """Kish's effective sample size of all weights ((sum w)^2 / sum w^2; n for "mc")."""
    effective_collisions: float
    """Kish's effective sample size of the collision episodes' weights (the collisions for "mc")."""
    mean_weight: float
    """Mean weight, 1 in expectation for a proposal that covers the nominal model (1 for "mc")."""
    warnings: tuple[str, ...]
    """Why the interval may be wrong (degenerate weights, too few collisions)."""
    fit_episodes: int = 0
    """Episodes spent fitting the proposal before this estimate ("is")."""

    def episodes_for(self, relative_error: float) -> float:
        """Episodes this estimator needs for a relative standard error of `relative_error` (inf if unknown)."""
        return self.relative_variance / relative_error**2 if math.isfinite(self.relative_variance) else math.inf


def monte_carlo(collided: np.ndarray) -> Estimate:
    """Plain Monte Carlo: the share of episodes with a collision and its Wilson interval."""
    c = np.asarray(collided, dtype=bool)
    n, k = len(c), int(c.sum())
    p = k / n if n else math.nan
    warnings = () if k >= MIN_EFFECTIVE_HITS else (f"only {k} collisions in {n} episodes: the interval is wide",)
    return Estimate("mc", n, k, p, wilson(k, n), (1 - p) / p if k else math.inf, float(n), float(k), 1.0, warnings)


def kish(w: np.ndarray) -> float:
    """Kish's effective sample size of weights `w`, (sum w)^2 / sum w^2 (0 for no weight)."""
    s2 = float(np.sum(w * w))
    return float(np.sum(w)) ** 2 / s2 if s2 > 0 else 0.0


def importance_sampling(collided: np.ndarray, log_weight: np.ndarray, fit_episodes: int = 0,
                        max_weight: float = math.inf) -> Estimate:
    """The importance-sampling estimate of the collision probability: the mean of w * collided over
    episodes drawn from the proposal, w = p_nominal / q_proposal (exact), with a normal 95 % interval
    from the sample variance, the effective sample sizes and the warnings of degenerate weights. Without
    a collision the interval's upper end is the Wilson bound of the proposal's collision share times
    `max_weight` (a defensive mixture's 1 / alpha bounds every weight)."""
    c = np.asarray(collided, dtype=bool)
    w = np.exp(np.asarray(log_weight, dtype=np.float64))
    n = len(c)
    contrib = np.where(c, w, 0.0)
    p = float(contrib.mean())
    sd = float(contrib.std(ddof=1)) if n > 1 else math.inf
    half = Z95 * sd / math.sqrt(n)
    eff = kish(contrib)
    warnings = []
    if eff < MIN_EFFECTIVE_HITS:
        warnings.append(f"weights degenerate: {eff:.1f} effective collisions (of {int(c.sum())}), fewer than "
                        f"{MIN_EFFECTIVE_HITS:g}; the interval is not to be trusted")
    if p > 0 and contrib.max() / contrib.sum() > MAX_TOP_SHARE:
        warnings.append(f"weights degenerate: one episode carries {100 * contrib.max() / contrib.sum():.0f} % "
                        "of the estimate")
    mean_w, se_w = float(w.mean()), float(w.std(ddof=1) / math.sqrt(n)) if n > 1 else math.inf
    if abs(mean_w - 1.0) > 4 * se_w + 0.05:
        warnings.append(f"mean weight {mean_w:.3f}, not 1: the proposal misses part of the nominal model")
    relvar = sd**2 / p**2 if p > 0 else math.inf
    ci = (max(0.0, p - half), p + half) if c.any() else (0.0, min(1.0, wilson(0, n)[1] * max_weight))
    return Estimate("is", n, int(c.sum()), p, ci, relvar, kish(w), eff, mean_w,
                    tuple(warnings), fit_episodes)


def overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Whether two intervals share a point."""
    return a[0] <= b[1] and b[0] <= a[1]
