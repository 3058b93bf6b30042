"""Per-world state that grows with the worlds it is asked about.

Drivers, followers and runners keep one row per world (an LSTM state, a reaction time, a failure flag)
and learn how many worlds there are from the rows they are reset with. `grow_rows` is the one rule for
making room: existing rows keep their values, new rows start at `fill`, nothing ever shrinks.

Several runs' objects of one kind (followers sharing a network, monitors, cycle machines) work on all
their rows in one call through `join`/`scatter`: each class has one method over rows, and a run alone
is the pack of one.
"""

from __future__ import annotations

import copy
import dataclasses
import operator
from operator import attrgetter
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T", np.ndarray, list)


def rows_needed(rows: Any) -> int:
    """How many rows a state must have to hold world indices `rows`: max(rows) + 1, or 0 if none."""
    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    if len(rows) and rows.min() < 0:
        raise IndexError(f"world indices must be >= 0, got {rows[rows < 0].tolist()}")
    return int(rows.max()) + 1 if len(rows) else 0


def grow_rows(state: T, rows: Any, fill: Any = 0) -> T:
    """`state` with at least `rows_needed(rows)` rows along axis 0, the new ones set to `fill`.

    An ndarray comes back as a new array of the same dtype and trailing shape when it grows (the same
    object when it is already big enough); a list is extended in place and returned."""
    need = rows_needed(rows)
    missing = need - len(state)
    if missing <= 0:
        return state
    if isinstance(state, list):
        state.extend([fill] * missing)
        return state
    extra = np.full((missing, *state.shape[1:]), fill, dtype=state.dtype)
    return np.concatenate([state, extra])


def join(members: list[Any], counts: list[int]) -> Any:
    """One object over the rows of `members` end to end (member k's first `counts[k]` rows), so that their
    class's methods over rows run once for all of them: a pack's runs are then the same code as a run
    alone, which is the pack of one (a member alone is its own join, and its methods work in place).

    The class names its per-world state in `ROWS` (arrays or lists; objects with `ROWS` of their own; or values
    whose type has `join_rows(values, counts)`, a value per member made one per row) and the methods its
    row methods call back on their owner in `PER_MEMBER` (each called with its own rows, offset to its own
    numbering, and the matching entries of any further row-aligned arrays, as `rows` order has them).
    The join is a shallow copy of the first member: everything else is shared, so only members that may
    share it (the same network, the same settings) may be joined. `scatter` writes its rows back."""
    if len(members) == 1:
        return members[0]
    joined = copy.copy(members[0])
    for name in _names(joined, "ROWS"):
        setattr(joined, name, _joined([getattr(m, name) for m in members], counts))
    for name in _names(joined, "PER_MEMBER"):
        setattr(joined, name, _per_member([getattr(m, name) for m in members], counts))
    return joined


def joinable(cls: type) -> bool:
    """Whether instances of `cls` may be joined: it names its `ROWS` itself (none, for a stateless one). An
    inherited `ROWS` does not count, so that a subclass whose methods read more of the member (its
    settings) never joins unasked."""
    return "ROWS" in vars(cls)


def scatter(joined: Any, members: list[Any], counts: list[int]) -> None:
    """Write the rows of `join(members, counts)` back into each member, after its methods ran on them
    (the per-member values `join_rows` made stay the members' own)."""
    if len(members) == 1:
        return
    starts = np.cumsum([0, *counts])
    for name in _names(joined, "ROWS"):
        value, owned = getattr(joined, name), [getattr(m, name) for m in members]
        if isinstance(value, (np.ndarray, list)):
            for part, start, n in zip(owned, starts[:-1], counts, strict=True):
                part[:n] = value[start:start + n]
        elif _names(value, "ROWS"):
            scatter(value, owned, counts)


class Joint:
    """`join(members, counts)` kept from one call to the next, for members that act on their joined rows
    every control step (a pack's runs: `mjarl.testing.methods.base.Lockstep`).

    After a join, each member's row arrays become views of the joined arrays, so that while nobody
    replaces an array, a call needs neither a new join nor a `scatter`: what the joined object writes in
    place is in the members' rows already, and the other way round. Whoever replaces an array is found out
    by identity: a member that did (a reset growing its rows, a checkpoint loaded) has that array joined
    again before the next call; a joined object whose method did (`self.accel = ...`) has the new array
    adopted by the members after the call, each member's attribute a view of its rows, as the member's
    own method would have replaced it alone. Arrays whose members hold more rows than `counts`, lists and
    `join_rows` values are joined and scattered on every call, as `join` and `scatter` do. The joined
    object's other attributes are taken again from the first member before each call, as `join`'s shallow
    copy would take them."""

    def __init__(self, members: list[Any], counts: list[int]) -> None:
        self.members, self.counts = list(members), [int(n) for n in counts]
        self.starts = np.cumsum([0, *self.counts]).tolist()
        self.joined = join(self.members, self.counts)
        self.names = _names(self.joined, "ROWS")
        self._own = frozenset(self.names) | frozenset(_names(self.joined, "PER_MEMBER"))  # the joined object's own
        self.nested: dict[str, Joint] = {}
        self.adopted: dict[str, tuple[np.ndarray, list[np.ndarray]]] = {}
        for name in self.names:
            self._take(name)

    def _take(self, name: str) -> None:
        """Field `name` joined anew from the members and, where it can be, adopted by them."""
        values = [getattr(m, name) for m in self.members]
        self.adopted.pop(name, None)
        self.nested.pop(name, None)
        if len(self.members) == 1:
            return
        first = values[0]
        if isinstance(first, np.ndarray) and all(isinstance(v, np.ndarray) and len(v) == n
                                                 for v, n in zip(values, self.counts, strict=True)):
            joined = np.concatenate(values) if len(values) > 1 else values[0]
            setattr(self.joined, name, joined)
            self._adopt(name, joined)
        elif _names(first, "ROWS") and not isinstance(first, (np.ndarray, list)):
            nested = Joint(values, self.counts)
            setattr(self.joined, name, nested.joined)
            self.nested[name] = nested
        else:
            setattr(self.joined, name, _joined(values, self.counts))

    def _adopt(self, name: str, joined: np.ndarray) -> None:
        views = [joined[a:b] for a, b in zip(self.starts[:-1], self.starts[1:], strict=True)]
        for member, view in zip(self.members, views, strict=True):
            setattr(member, name, view)
        self.adopted[name] = (joined, views)

    def current(self) -> Any:
        """The joined object, brought up to date with the members (before a call)."""
        if len(self.members) == 1:
            return self.joined
        joined, own = self.joined, self._own
        joined.__dict__.update({k: v for k, v in vars(self.members[0]).items() if k not in own})
        for name in self.names:
            if name in self.adopted:
                array, views = self.adopted[name]
                if getattr(joined, name) is array and _all_are(map(attrgetter(name), self.members), views):
                    continue
                self._take(name)
            elif name in self.nested:
                nested = self.nested[name]
                if _all_are(map(attrgetter(name), self.members), nested.members):
                    setattr(joined, name, nested.current())
                    continue
                self._take(name)
            else:
                self._take(name)
        return joined

    def settle(self) -> None:
        """Write back what a call changed that the members do not share yet (after a call)."""
        if len(self.members) == 1:
            return
        joined = self.joined
        for name in self.names:
            value = getattr(joined, name)
            if name in self.adopted:
                if value is self.adopted[name][0]:
                    continue
                if isinstance(value, np.ndarray) and value.ndim and len(value) == self.starts[-1]:
                    self._adopt(name, value)  # replaced by the call: the members take their rows of it
                    continue
                self.adopted.pop(name)  # replaced by something else: written back, joined again next call
            elif name in self.nested:
                nested = self.nested[name]
                if value is nested.joined:
                    nested.settle()
                    continue
                self.nested.pop(name)
            owned = [getattr(m, name) for m in self.members]
            if isinstance(value, (np.ndarray, list)):
                for part, start, n in zip(owned, self.starts[:-1], self.counts, strict=True):
                    part[:n] = value[start:start + n]
            elif _names(value, "ROWS"):
                scatter(value, owned, self.counts)

    def call(self, method: str, *args: Any) -> Any:
        """`getattr(join(...), method)(*args)` with its rows written back (`join`, call, `scatter`)."""
        out = getattr(self.current(), method)(*args)
        self.settle()
        return out


def _all_are(values: Any, expected: list[Any]) -> bool:
    """Whether each of `values` is (the same object as) its entry of `expected` (C loops: a step's cost)."""
    return all(map(operator.is_, values, expected))


def frozen_value(cls: type, fields: dict[str, Any]) -> Any:
    """An instance of dataclass `cls` (frozen, without `__post_init__`) holding `fields`, made without the
    generated `__init__`, whose per-field `object.__setattr__` is a per-step cost (`Observation.of_rows`,
    `Step.of`, `join_fields`); the object is the same."""
    value: Any = object.__new__(cls)
    value.__dict__.update(fields)
    return value


def join_fields(items: list[Any]) -> Any:
    """Dataclass instances of one type (an `Observation`, a `Step`) with their rows end to end, field by
    field (dataclass fields joined the same way); a single one as it is."""
    if len(items) == 1:
        return items[0]
    own = getattr(type(items[0]), "join_values", None)  # a class that joins its values faster itself
    joined = own(items) if own is not None else None
    if joined is not None:
        return joined
    fields = {}
    for f in dataclasses.fields(items[0]):
        values = [getattr(item, f.name) for item in items]
        fields[f.name] = join_fields(values) if dataclasses.is_dataclass(values[0]) else concat(values)
    cls = type(items[0])
    if hasattr(cls, "__post_init__"):  # it checks its fields: made the usual way
        return cls(**fields)
    return frozen_value(cls, fields)


def concat(arrays: list[np.ndarray]) -> np.ndarray:
    """Arrays end to end; a single one as it is (work on it is then in place)."""
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)


def split(joined: np.ndarray, counts: list[int]) -> list[np.ndarray]:
    """A joined reply (rows end to end) cut back into one part per member (views, as `np.split`'s)."""
    if len(counts) == 1:
        return [joined]
    parts, start = [], 0
    for n in counts:
        parts.append(joined[start:start + n])
        start += n
    return parts


def _names(owner: Any, kind: str) -> tuple[str, ...]:
    return getattr(type(owner), kind, ())


def _joined(values: list[Any], counts: list[int]) -> Any:
    first = values[0]
    if isinstance(first, np.ndarray):
        return np.concatenate([v[:n] for v, n in zip(values, counts, strict=True)])
    if isinstance(first, list):
        return [x for v, n in zip(values, counts, strict=True) for x in v[:n]]
    if _names(first, "ROWS"):
        return join(values, counts)
    return type(first).join_rows(values, counts)


def _per_member(methods: list[Any], counts: list[int]) -> Any:
    starts = np.cumsum([0, *counts])

    def call(rows: np.ndarray, *aligned: np.ndarray) -> None:
        for k, method in enumerate(methods):  # each member's rows, in the order `rows` has them
            mine = (rows >= starts[k]) & (rows < starts[k + 1])
            if mine.any():
                method(rows[mine] - starts[k], *(a[mine] for a in aligned))

    return call
