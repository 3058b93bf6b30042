"""mjarl.nn.exact as it was before issue 32: its numpy definitions, the reference that the compiled
kernels (`mjarl.nn.kernels`) must reproduce bit for bit (tests/test_kernels.py). Kept verbatim below the
docstring; not imported by mjarl."""

from __future__ import annotations

import numpy as np

_LN2_HI = 6.93147180369123816490e-01  # ln 2 split in two: k * _LN2_HI is exact for |k| < 2^20
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_EXP_TERMS = 14  # Taylor terms of exp on |r| <= ln2 / 2: the 15th is below 1e-18 relative
_SQRT_HALF = 0.70710678118654752440
_EXP_MAX = 709.0  # beyond: inf (exp(709.78) overflows float64)
_EXP_MIN = -745.0  # below: 0


def _horner(coefficients: list[float], x: np.ndarray) -> np.ndarray:
    """sum_i coefficients[i] x^i, evaluated from the highest power down, one multiply and one add a term
    (in place: separate roundings, never a fused multiply-add)."""
    out = np.array(x * coefficients[-1], dtype=np.float64)  # an array even for a 0-d x (in place below)
    out += coefficients[-2]
    for c in reversed(coefficients[:-2]):
        np.multiply(out, x, out=out)
        np.add(out, c, out=out)
    return out


_EXP_COEFFS = [1.0]
for _n in range(1, _EXP_TERMS + 1):
    _EXP_COEFFS.append(_EXP_COEFFS[-1] / _n)
_EXPM1_SMALL = 0.25  # below it expm1 sums its series directly (exp(x) - 1 would cancel)


def exp(x: np.ndarray) -> np.ndarray:
    """e^x. x = k ln 2 + r with integer k and |r| <= ln 2 / 2; e^r by its Taylor series, times 2^k."""
    x = np.asarray(x, dtype=np.float64)
    clipped = np.clip(np.where(np.isnan(x), 0.0, x), _EXP_MIN, _EXP_MAX)
    k = np.rint(clipped * _INV_LN2)
    r = (clipped - k * _LN2_HI) - k * _LN2_LO
    out = np.ldexp(_horner(_EXP_COEFFS, r), k.astype(np.int64))
    out = np.where(x > _EXP_MAX, np.inf, out)
    out = np.where(x < _EXP_MIN, 0.0, out)
    return np.where(np.isnan(x), np.nan, out)


def expm1(x: np.ndarray) -> np.ndarray:
    """e^x - 1, accurate near 0 (its series there, `exp(x) - 1` elsewhere)."""
    x = np.asarray(x, dtype=np.float64)
    small = x * _horner(_EXP_COEFFS[1:], x)  # x + x^2/2 + ...
    return np.where(np.abs(x) < _EXPM1_SMALL, small, exp(x) - 1.0)


_ATANH_TERMS = 12  # log's series in s = (m-1)/(m+1), |s| <= 0.1716: the 13th odd term is below 1e-19


def log(x: np.ndarray) -> np.ndarray:
    """Natural logarithm. x = m 2^e with m in [sqrt(1/2), sqrt(2)); log m = 2 atanh((m-1)/(m+1)) by its series."""
    x = np.asarray(x, dtype=np.float64)
    safe = np.where(x > 0, x, 1.0)
    safe = np.where(np.isfinite(safe), safe, 1.0)
    m, e = np.frexp(safe)  # exact: m in [0.5, 1)
    low = m < _SQRT_HALF
    m = np.where(low, m * 2.0, m)
    e = (e - low).astype(np.float64)
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    series = _horner([1.0 / (2 * i + 1) for i in range(_ATANH_TERMS)], s2)
    out = e * _LN2_HI + (e * _LN2_LO + 2.0 * s * series)
    out = np.where(x == 0, -np.inf, out)
    out = np.where(x < 0, np.nan, out)
    out = np.where(np.isposinf(x), np.inf, out)
    return np.where(np.isnan(x), np.nan, out)


def log1p(x: np.ndarray) -> np.ndarray:
    """log(1 + x), accurate for small x: log(u) corrected by the rounding of u = 1 + x (Goldberg)."""
    x = np.asarray(x, dtype=np.float64)
    u = 1.0 + x
    d = u - 1.0
    corrected = log(u) * (x / np.where(d == 0, 1.0, d))
    return np.where(d == 0, x, corrected)


def tanh(x: np.ndarray) -> np.ndarray:
    """Hyperbolic tangent: sign(x) t with t = expm1(2|x|) / (expm1(2|x|) + 2); 1 beyond |x| = 20."""
    x = np.asarray(x, dtype=np.float64)
    a = np.minimum(np.abs(x), 20.0)
    em = expm1(2.0 * a)
    t = em / (em + 2.0)
    return np.where(x < 0, -t, t)


def sigmoid(x: np.ndarray) -> np.ndarray:
    """1 / (1 + e^-x), computed on e^-|x| so that neither side overflows."""
    x = np.asarray(x, dtype=np.float64)
    z = exp(-np.abs(x))
    return np.where(x >= 0, 1.0 / (1.0 + z), z / (1.0 + z))


def lstm_gates(gates: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """An LSTM's gate activations from its pre-activations (..., 4H) in PyTorch's order: sigmoid of the
    input, forget and output gates and tanh of the cell gate, as tanh(x) = 2 sigmoid(2x) - 1 (absolute
    error below 1e-15), all from one `sigmoid` call."""
    size = gates.shape[-1] // 4
    z = np.array(gates, dtype=np.float64)
    z[..., 2 * size:3 * size] *= 2.0
    s = sigmoid(z)
    g = 2.0 * s[..., 2 * size:3 * size] - 1.0
    return s[..., :size], s[..., size:2 * size], g, s[..., 3 * size:]


SOFTPLUS_THRESHOLD = 20.0
"""Above it softplus(x) is x, as in torch.nn.functional.softplus."""


def softplus(x: np.ndarray) -> np.ndarray:
    """log(1 + e^x); x itself above SOFTPLUS_THRESHOLD."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x > SOFTPLUS_THRESHOLD, x, log1p(exp(np.minimum(x, SOFTPLUS_THRESHOLD))))


def powi(x: np.ndarray, n: int) -> np.ndarray:
    """x^n for a non-negative integer n, by repeated squaring (numpy's float power calls libm's pow)."""
    if n < 0 or int(n) != n:
        raise ValueError(f"powi takes a non-negative integer exponent, got {n!r}")
    x = np.asarray(x, dtype=np.float64)
    out, base, n = np.ones_like(x), x, int(n)
    while n:
        if n & 1:
            out = out * base
        base = base * base
        n >>= 1
    return out


def power(x: np.ndarray, exponent: float) -> np.ndarray:
    """x^exponent for x >= 0: `powi` for an integral exponent, else exp(exponent log x)."""
    if float(exponent).is_integer() and exponent >= 0:
        return powi(x, int(exponent))
    return exp(exponent * log(x))


def linear(x: np.ndarray, weight: np.ndarray, bias: np.ndarray | None = None) -> np.ndarray:
    """x (..., K) @ weight (M, K)^T (+ bias (M,)), batch-invariant and CPU-independent (see module docstring).
    With a leading learner axis: x (L, R, K), weight (L, M, K), bias (L, M) -> (L, R, M)."""
    if weight.ndim == 3:
        out = np.einsum("lrk,lmk->lrm", x, weight, optimize=False)
        return out if bias is None else out + bias[:, None, :]
    out = np.einsum("...k,mk->...m", x, weight, optimize=False)
    return out if bias is None else out + bias


# The gradients are written as `linear` is, one dot product of two contiguous rows per output element
# (numpy's fastest einsum loop, and a summation order fixed by the row length alone).
def matmul_in(dy: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """The input gradient of `linear`: dy (L, R, M) @ weight (L, M, K) -> (L, R, K)."""
    return np.einsum("lrm,lkm->lrk", dy, np.ascontiguousarray(weight.transpose(0, 2, 1)), optimize=False)


def matmul_weight(dy: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The weight gradient of `linear`: dy (L, R, M)^T @ x (L, R, K) -> (L, M, K)."""
    return np.einsum("lmr,lkr->lmk", np.ascontiguousarray(dy.transpose(0, 2, 1)),
                     np.ascontiguousarray(x.transpose(0, 2, 1)), optimize=False)


def rows_sum(dy: np.ndarray) -> np.ndarray:
    """The bias gradient of `linear`: dy (L, R, M) summed over R -> (L, M)."""
    return np.einsum("lrm->lm", dy, optimize=False)
