"""Signal temporal logic (STL) over mjarl's signals: a parser for a small fragment and its quantitative
robustness, vectorised over worlds.

The language (docs/requirements.md)::

    formula := formula 'or' formula | formula 'and' formula | unary ('U' [interval] unary)?
    unary   := 'not' unary | 'G' [interval] unary | 'F' [interval] unary | '(' formula ')' | atom
    atom    := SIGNAL op NUMBER | NUMBER op SIGNAL          op := '<' | '<=' | '>' | '>='
    interval := '[' NUMBER ',' NUMBER ']'                    (seconds, from the current sample)

`always`, `eventually`, `until`, `!`, `&`/`&&` and `|`/`||` are accepted as rtamt spells them. `and`
binds tighter than `or`; `U` tighter than both. A bound must be a multiple of the sample period (as rtamt
requires); without an interval an operator reaches to the end of the trace.

Robustness is rtamt's offline discrete-time semantics (rtamt 0.4.10,
`rtamt.semantics.stl.discrete_time.offline.ast_visitor`), sample k at time k * dt:
`x >= c` and `x > c` give x - c, `x <= c` and `x < c` give c - x (in the signal's units), `not` negates,
`and`/`or` are min/max, `G[a,b]` the min over samples k+a..k+b, `F[a,b]` the max, and
`p U[a,b] q` the max over m in [a,b] of min(q at k+m, min of p over k..k+m-1).

A trace shorter than an operator's window (an episode that ended early, at a collision) is treated as
rtamt treats it: samples past its end count as absent, which is +inf inside G (vacuously kept), -inf
inside F and for U's right operand (never reached), +inf for U's left one. So `G[5,60](t_h >= 1.9)` on
an episode that ended at 3 s is +inf: a collision is its own requirement (`G(collision < 0.5)`).
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from mjarl.errors import MjarlError

MAX_FORMULA_CHARS = 2000
"""A longer formula is refused unread: a requirement is a line, and a case file carries its formulas."""
MAX_DEPTH = 50
"""Nesting depth at most (a formula of a case file is data from elsewhere: no recursion blow-up)."""


class FormulaError(MjarlError):
    """A malformed STL formula: the message names the bad token and its position (0-based character)."""


@dataclasses.dataclass(frozen=True)
class Compare:
    """`signal op value`: the robustness is signal - value (> and >=) or value - signal (< and <=)."""

    signal: str
    """The signal's name (a key of the traces handed to `robustness`)."""
    op: str
    """One of '<', '<=', '>', '>='."""
    value: float
    """The threshold, in the signal's units."""


@dataclasses.dataclass(frozen=True)
class Not:
    """`not child`: the negated robustness."""

    child: Formula
    """The negated formula."""


@dataclasses.dataclass(frozen=True)
class Binary:
    """`left and right` (min) or `left or right` (max)."""

    op: str
    """'and' or 'or'."""
    left: Formula
    """The left operand."""
    right: Formula
    """The right operand."""


@dataclasses.dataclass(frozen=True)
class Temporal:
    """`G[lo,hi] child`, `F[lo,hi] child` or `left U[lo,hi] child` (the interval in seconds)."""

    op: str
    """'G', 'F' or 'U'."""
    child: Formula
    """The operand (U's right operand)."""
    lo_s: float = 0.0
    """The window's start, s after the current sample."""
    hi_s: float | None = None
    """The window's end, s after the current sample; None: to the end of the trace."""
    left: Formula | None = None
    """U's left operand (None for G and F)."""


Formula = Compare | Not | Binary | Temporal

_TOKEN = re.compile(r"\s*(?:(?P<num>[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z_0-9]*)"
                    r"|(?P<op><=|>=|&&|\|\||[<>()\[\],!&|]))")
_WORDS = {"always": "G", "eventually": "F", "until": "U", "&&": "and", "&": "and", "||": "or", "|": "or",
          "!": "not"}


def _tokens(text: str) -> list[tuple[str, str, int]]:
    """(kind, text, position) of every token; kind is 'num', 'name' or 'op'; an 'end' token closes."""
    found, at = [], 0
    while at < len(text):
        m = _TOKEN.match(text, at)
        if m is None or m.end() == at:
            if text[at:].strip() == "":
                break
            where = at + len(text[at:]) - len(text[at:].lstrip())
            raise FormulaError(f"bad token {text[where]!r} at position {where} in {text!r}")
        kind = m.lastgroup or "op"
        value = m.group(kind)
        found.append((kind, _WORDS.get(value, value), m.start(kind)))
        at = m.end()
    found.append(("end", "", len(text)))
    return found


class _Parser:
    """Recursive descent over `_tokens`, one method per grammar rule of the module docstring."""

    def __init__(self, text: str, signals: tuple[str, ...]) -> None:
        self.text, self.signals = text, signals
        self.tokens, self.at, self.depth = _tokens(text), 0, 0

    def peek(self) -> tuple[str, str, int]:
        return self.tokens[self.at]

    def take(self) -> tuple[str, str, int]:
        token = self.tokens[self.at]
        self.at += 1
        return token

    def fail(self, expected: str) -> FormulaError:
        kind, value, pos = self.peek()
        shown = "the end" if kind == "end" else repr(value)
        return FormulaError(f"bad token {shown} at position {pos} in {self.text!r}: expected {expected}")

    def expect(self, value: str) -> None:
        if self.peek()[1] != value or self.peek()[0] == "end":
            raise self.fail(repr(value))
        self.take()

    def formula(self) -> Formula:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise self.fail(f"a formula nested at most {MAX_DEPTH} deep")
        node = self.conjunction()
        while self.peek()[1] == "or":
            self.take()
            node = Binary("or", node, self.conjunction())
        self.depth -= 1
        return node

    def conjunction(self) -> Formula:
        node = self.until()
        while self.peek()[1] == "and":
            self.take()
            node = Binary("and", node, self.until())
        return node

    def until(self) -> Formula:
        node = self.unary()
        if self.peek()[1] == "U":
            self.take()
            lo, hi = self.interval()
            node = Temporal("U", self.unary(), lo, hi, left=node)
        return node

    def unary(self) -> Formula:
        kind, value, _ = self.peek()
        if value == "not":
            self.take()
            return Not(self.nested(self.unary))
        if kind == "name" and value in ("G", "F"):
            self.take()
            lo, hi = self.interval()
            return Temporal(value, self.nested(self.unary), lo, hi)
        if value == "(":
            self.take()
            node = self.formula()
            self.expect(")")
            return node
        return self.atom()

    def nested(self, rule):  # noqa: ANN001, ANN202 - a bound method of this class
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise self.fail(f"a formula nested at most {MAX_DEPTH} deep")
        node = rule()
        self.depth -= 1
        return node

    def interval(self) -> tuple[float, float | None]:
        if self.peek()[1] != "[":
            return 0.0, None
        self.take()
        lo = self.number("the interval's start (s)")
        self.expect(",")
        pos = self.peek()[2]
        hi = self.number("the interval's end (s)")
        self.expect("]")
        if not 0 <= lo <= hi:
            raise FormulaError(f"bad interval [{lo:g}, {hi:g}] at position {pos} in {self.text!r}: expected "
                               "0 <= start <= end (s)")
        return lo, hi

    def number(self, what: str) -> float:
        kind, value, _ = self.peek()
        if kind != "num" or not math.isfinite(float(value)):
            raise self.fail(what)
        self.take()
        return float(value)

    def atom(self) -> Formula:
        kind, value, _ = self.peek()
        if kind == "num":
            number = self.number("a number")
            op = self.comparison()
            signal = self.signal()
            return Compare(signal, {"<": ">", "<=": ">=", ">": "<", ">=": "<="}[op], number)
        if kind == "name":
            signal = self.signal()
            op = self.comparison()
            return Compare(signal, op, self.number("a number"))
        raise self.fail("a signal, a number, '(', 'not', 'G' or 'F'")

    def signal(self) -> str:
        kind, value, _ = self.peek()
        if kind != "name" or value not in self.signals:
            raise self.fail(f"a signal ({', '.join(self.signals)})")
        self.take()
        return value

    def comparison(self) -> str:
        if self.peek()[1] not in ("<", "<=", ">", ">="):
            raise self.fail("a comparison (<, <=, >, >=)")
        return self.take()[1]


def parse(text: str, signals: tuple[str, ...]) -> Formula:
    """The formula `text` over the signal names `signals`; `FormulaError` (naming the bad token and its
    position) for anything else."""
    if not isinstance(text, str):
        raise FormulaError(f"a formula must be a string, got {type(text).__name__}")
    if len(text) > MAX_FORMULA_CHARS:
        raise FormulaError(f"a formula of {len(text)} characters is longer than {MAX_FORMULA_CHARS}")
    parser = _Parser(text, signals)
    node = parser.formula()
    if parser.peek()[0] != "end":
        raise parser.fail("'and', 'or', 'U' or the end")
    return node


def signals_of(node: Formula) -> set[str]:
    """The signal names a formula reads."""
    if isinstance(node, Compare):
        return {node.signal}
    if isinstance(node, Not):
        return signals_of(node.child)
    if isinstance(node, Binary):
        return signals_of(node.left) | signals_of(node.right)
    return signals_of(node.child) | (signals_of(node.left) if node.left is not None else set())


def to_text(node: Formula) -> str:
    """The formula written back in rtamt's syntax, fully parenthesised (seconds as bounds)."""
    if isinstance(node, Compare):
        return f"({node.signal} {node.op} {node.value!r})"
    if isinstance(node, Not):
        return f"(not {to_text(node.child)})"
    if isinstance(node, Binary):
        return f"({to_text(node.left)} {node.op} {to_text(node.right)})"
    word = {"G": "always", "F": "eventually", "U": "until"}[node.op]
    bounds = "" if node.hi_s is None else f"[{node.lo_s!r},{node.hi_s!r}]"
    if node.op == "U":
        assert node.left is not None
        return f"({to_text(node.left)} {word}{bounds} {to_text(node.child)})"
    return f"({word}{bounds} {to_text(node.child)})"


def samples(seconds: float, dt: float, text: str = "") -> int:
    """`seconds` in sample periods `dt`; `FormulaError` unless a whole number of them (as rtamt)."""
    k = seconds / dt
    if abs(k - round(k)) > 1e-6:
        raise FormulaError(f"the bound {seconds:g} s in {text!r} is not a multiple of the sample period {dt:g} s")
    return int(round(k))


def check_bounds(node: Formula, dt: float, text: str = "") -> None:
    """Refuse a formula whose bounds are not whole sample periods of `dt`."""
    if isinstance(node, Temporal):
        samples(node.lo_s, dt, text)
        if node.hi_s is not None:
            samples(node.hi_s, dt, text)
    for child in (getattr(node, "child", None), getattr(node, "left", None), getattr(node, "right", None)):
        if child is not None:
            check_bounds(child, dt, text)


def _window(x: np.ndarray, lo: int, hi: int, fill: float, reduce: np.ufunc) -> np.ndarray:
    """`reduce` (minimum or maximum) of x[:, k+lo .. k+hi] for every k, past the end `fill`: a sliding
    window by doubling (a window of 2w is two of w), O(T log(hi - lo)), exact since min and max are."""
    n, t = x.shape
    width = hi - lo + 1
    padded = np.concatenate([x, np.full((n, hi + 1), fill)], axis=1)[:, lo:]
    span, block = 1, padded
    while span * 2 <= width:
        block = reduce(block[:, : block.shape[1] - span], block[:, span:])
        span *= 2
    return reduce(block[:, :t], block[:, width - span: width - span + t])


def robustness(node: Formula, traces: dict[str, np.ndarray], lengths: np.ndarray, dt: float) -> np.ndarray:
    """The robustness signal (N, T) of `node` over `traces` ({signal: (N, T)}, world i's samples
    0..lengths[i]-1 valid, the rest ignored), sample period `dt` s. Entries past a world's length are
    meaningless."""
    first = next(iter(traces.values()))
    absent = np.arange(first.shape[1])[None, :] >= np.asarray(lengths)[:, None]
    return _rho(node, traces, absent, dt)


def _rho(node: Formula, traces: dict[str, np.ndarray], absent: np.ndarray, dt: float) -> np.ndarray:
    if isinstance(node, Compare):
        x = np.asarray(traces[node.signal], dtype=np.float64)
        return x - node.value if node.op in (">", ">=") else node.value - x
    if isinstance(node, Not):
        return -_rho(node.child, traces, absent, dt)
    if isinstance(node, Binary):
        reduce = np.minimum if node.op == "and" else np.maximum
        return reduce(_rho(node.left, traces, absent, dt), _rho(node.right, traces, absent, dt))
    child = _rho(node.child, traces, absent, dt)
    lo = samples(node.lo_s, dt)
    hi = None if node.hi_s is None else samples(node.hi_s, dt)
    if node.op == "U":
        assert node.left is not None
        return _until(np.where(absent, np.inf, _rho(node.left, traces, absent, dt)),
                      np.where(absent, -np.inf, child), lo, hi)
    fill = np.inf if node.op == "G" else -np.inf
    reduce = np.minimum if node.op == "G" else np.maximum
    child = np.where(absent, fill, child)
    if hi is None:  # to the end: a running reduction from the back, then shifted by lo
        tail = reduce.accumulate(child[:, ::-1], axis=1)[:, ::-1]
        return np.concatenate([tail[:, lo:], np.full((child.shape[0], min(lo, child.shape[1])), fill)], axis=1)
    return _window(child, lo, hi, fill, reduce)


def _until(left: np.ndarray, right: np.ndarray, lo: int, hi: int | None) -> np.ndarray:
    """max over m in [lo, hi] of min(right[k+m], min(left[k..k+m-1])), absent samples already filled."""
    n, t = left.shape
    if hi is None:  # no interval (lo is 0): rtamt's recursion rho[k] = max(right[k], min(left[k], rho[k+1]))
        out, after = np.empty((n, t)), np.full(n, -np.inf)
        for k in range(t - 1, -1, -1):
            after = np.maximum(right[:, k], np.minimum(left[:, k], after))
            out[:, k] = after
        return out
    best = np.full((n, t), -np.inf)
    held = np.full((n, t), np.inf)  # min of left over k..k+m-1
    pad_left = np.concatenate([left, np.full((n, hi + 1), np.inf)], axis=1)
    pad_right = np.concatenate([right, np.full((n, hi + 1), -np.inf)], axis=1)
    for m in range(hi + 1):
        if m >= lo:
            best = np.maximum(best, np.minimum(pad_right[:, m:m + t], held))
        held = np.minimum(held, pad_left[:, m:m + t])
        if m >= t and m >= lo:
            break  # every sample's window is past its trace: nothing more can be reached
    return best
