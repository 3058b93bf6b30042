"""STL requirements: the parser refuses malformed formulas by token and position, and the vectorised
robustness equals rtamt's offline discrete-time monitor on recorded and random traces."""

from __future__ import annotations

import numpy as np
import pytest

from mjarl.errors import MjarlError
from mjarl.testing import requirements, stl

DT = 0.04
SIG = requirements.NAMES


@pytest.fixture(scope="module")
def recorded() -> dict[str, np.ndarray]:
    """30 s of 16 worlds, idm follower, a lead of random piecewise-constant commands ({signal: (16, 751)})."""
    from mjarl.episodes.arena import Arena
    from mjarl.sim.spec import DEFAULT_PHYSICS, PHYSICS
    from mjarl.sim.tasks import get_spec

    spec = get_spec("highway", "attack_17_30", lead_speed_mps=(12.0, 35.0), follower="idm", episode_s=30.0,
                    **PHYSICS[DEFAULT_PHYSICS])
    arena = Arena(spec, 16, seed=3)
    arena.reset()
    record = requirements.SignalRecord(16, spec.episode_steps + 1, (requirements.LIBRARY["no_collision"],))
    rows = np.arange(16)
    record.put(rows, np.zeros(16, dtype=np.int64), arena.obs)
    rng = np.random.default_rng(0)
    cmd = np.zeros(16)
    for k in range(1, spec.episode_steps + 1):
        change = rng.random(16) < 0.02  # hold each command about 2 s: manoeuvres, not noise
        cmd = np.where(change, rng.uniform(-6.0, 2.0, 16), cmd)
        record.put(rows, np.full(16, k), arena.step(cmd).obs)
    return record.values


def rtamt_robustness(text: str, trace: dict[str, np.ndarray], names: tuple[str, ...]) -> np.ndarray:
    """rtamt's offline discrete-time robustness signal of `text` on one trace, sampled every 40 ms."""
    rtamt = pytest.importorskip("rtamt")
    spec = rtamt.StlDiscreteTimeOfflineSpecification()
    for name in names:
        spec.declare_var(name, "float")
    spec.spec = text
    spec.set_sampling_period(40, "ms", 0.1)
    spec.parse()
    n = len(trace[names[0]])
    out = spec.evaluate({"time": [k * DT for k in range(n)], **{k: [float(v) for v in trace[k]] for k in names}})
    return np.array([v for _, v in out])


def assert_same(mine: np.ndarray, theirs: np.ndarray) -> None:
    """Equal to 1e-9, infinities in the same places."""
    assert mine.shape == theirs.shape
    assert np.array_equal(np.isinf(mine), np.isinf(theirs)) and np.array_equal(mine[np.isinf(mine)],
                                                                              theirs[np.isinf(theirs)])
    finite = np.isfinite(mine)
    assert np.max(np.abs(mine[finite] - theirs[finite]), initial=0.0) <= 1e-9


RECORDED_FORMULAS = (
    "G[0.4,2](t_h >= 1.9)",
    "F[0,1](ttc < 4) or G[0,0.8](gap > 30)",
    "(v_rel > -1) U[0.2,1.2] (a_f < -0.5)",
    "not G[0,1.6](a_lead >= -2 and v_f <= 30)",
    "G(t_h > 1.5) and F(collision >= 0.5)",
)


def test_robustness_equals_rtamt_on_1000_recorded_traces(recorded):
    """1040 traces cut from recorded episodes (100 samples from every 10th sample), a third of them cut short
    as a collision would; the whole robustness signal, not just its first sample."""
    starts = range(0, 751 - 100, 10)
    traces = {k: np.concatenate([v[:, s:s + 100] for s in starts]) for k, v in recorded.items()}
    n = len(traces["t_h"])
    assert n >= 1000
    lengths = np.where(np.arange(n) % 3 == 0, 2 + np.arange(n) % 97, 100)
    for text in RECORDED_FORMULAS:
        node = stl.parse(text, SIG)
        used = tuple(sorted(stl.signals_of(node)))
        mine = stl.robustness(node, traces, lengths, DT)
        for i in range(n):
            one = {k: traces[k][i, :lengths[i]] for k in used}
            assert_same(mine[i, :lengths[i]], rtamt_robustness(stl.to_text(node), one, used))


def random_formula(rng: np.random.Generator, depth: int = 0) -> str:
    """A random formula of the fragment over x and y, bounds in whole 40 ms steps."""
    pick = rng.integers(0, 7) if depth < 3 else 0
    if pick == 0:
        return f"({'xy'[rng.integers(2)]} {['<', '<=', '>', '>='][rng.integers(4)]} {rng.normal():.3f})"
    if pick == 1:
        return f"(not {random_formula(rng, depth + 1)})"
    if pick in (2, 3):
        op = "and" if pick == 2 else "or"
        return f"({random_formula(rng, depth + 1)} {op} {random_formula(rng, depth + 1)})"
    lo = int(rng.integers(0, 6))
    bounds = "" if rng.random() < 0.2 else f"[{lo * DT:.2f},{(lo + int(rng.integers(0, 8))) * DT:.2f}]"
    if pick == 6:
        return f"({random_formula(rng, depth + 1)} U{bounds} {random_formula(rng, depth + 1)})"
    return f"({'GF'[pick - 4]}{bounds} {random_formula(rng, depth + 1)})"


def test_robustness_equals_rtamt_on_random_formulas_and_traces():
    rng = np.random.default_rng(1)
    for _ in range(60):
        node = stl.parse(random_formula(rng), ("x", "y"))
        traces = {k: rng.normal(size=(8, 30)) for k in ("x", "y")}
        lengths = rng.integers(2, 31, size=8)  # rtamt refuses a trace of one sample
        mine = stl.robustness(node, traces, lengths, DT)
        for i in range(8):
            one = {k: traces[k][i, :lengths[i]] for k in ("x", "y")}
            assert_same(mine[i, :lengths[i]], rtamt_robustness(stl.to_text(node), one, ("x", "y")))


@pytest.mark.parametrize("c", [0.5, 1.9, 2.0])
def test_always_headway_is_min_headway_minus_c_exactly(recorded, c):
    node = stl.parse(f"G(t_h >= {c})", SIG)
    lengths = np.array([751, 400, 17, 2] * 4)
    rob = stl.robustness(node, recorded, lengths, DT)[:, 0]
    expected = [np.min(recorded["t_h"][i, :lengths[i]]) - c for i in range(16)]
    assert rob.tolist() == expected  # exactly, not to a tolerance
    bounded = stl.robustness(stl.parse(f"G[0.4,8](t_h >= {c})", SIG), recorded, lengths, DT)[:, 0]
    assert bounded[0] == np.min(recorded["t_h"][0, 10:201]) - c


def test_a_window_past_an_early_end_is_vacuous_as_in_rtamt():
    traces = {"x": np.array([[-1.0, -2.0, -3.0, 0.0]])}
    lengths = np.array([3])
    assert stl.robustness(stl.parse("G[0.2,1](x > 0)", ("x",)), traces, lengths, DT)[0, 0] == np.inf
    assert stl.robustness(stl.parse("F[0.2,1](x > 0)", ("x",)), traces, lengths, DT)[0, 0] == -np.inf
    assert stl.robustness(stl.parse("G[0.04,1](x > 0)", ("x",)), traces, lengths, DT)[0, 0] == -3.0


@pytest.mark.parametrize(("text", "token", "position"), [
    ("G[5,60](t_h >= 1.9", "the end", 18),
    ("G[5,60](t_h => 1.9)", "'='", 12),
    ("G[5,60](headway >= 1.9)", "'headway'", 8),
    ("G[5;60](t_h >= 1.9)", "';'", 3),
    ("t_h >= 1.9 and", "the end", 14),
    ("F[0,10](gap < 5) foo", "'foo'", 17),
    ("G[a,60](t_h >= 1)", "'a'", 2),
    ("t_h >= 1.9 $", "'$'", 11),
])
def test_a_malformed_formula_is_refused_naming_its_token(text, token, position):
    with pytest.raises(stl.FormulaError) as err:
        stl.parse(text, SIG)
    message = str(err.value)
    assert "\n" not in message and f"bad token {token} at position {position}" in message
    assert isinstance(err.value, MjarlError)


def test_bad_intervals_and_bounds_are_refused():
    with pytest.raises(stl.FormulaError, match="0 <= start <= end"):
        stl.parse("G[6,5](t_h >= 1)", SIG)
    with pytest.raises(stl.FormulaError, match="not a multiple of the sample period"):
        requirements.check_period((requirements.Requirement("a", "G[0,0.05](t_h >= 1)"),), DT)
    with pytest.raises(stl.FormulaError, match="nested at most"):
        stl.parse("not " * 60 + "t_h > 1", SIG)


def test_parse_reads_the_documented_fragment():
    node = stl.parse("(t_h >= 1) U[0,5] (gap > 3) and not F[0,10](ttc < 1.5) or 2 < v_f", SIG)
    assert isinstance(node, stl.Binary) and node.op == "or"
    assert node.right == stl.Compare("v_f", ">", 2.0)
    conj = node.left
    assert isinstance(conj, stl.Binary) and conj.op == "and" and isinstance(conj.left, stl.Temporal)
    assert conj.left.op == "U" and (conj.left.lo_s, conj.left.hi_s) == (0.0, 5.0)
    assert stl.parse("always[0,1](eventually (t_h > 1))", SIG) == stl.parse("G[0,1](F(t_h > 1))", SIG)


def test_library_entries_parse_and_r157_follows_its_table():
    for req in requirements.LIBRARY.values():
        assert req.source and stl.signals_of(req.node) <= set(SIG)
    r157 = requirements.LIBRARY["r157_t_front"]

    def rob(v_kmh: float, t_h: float) -> float:
        return requirements.robustness_of((r157,), {"v_f": np.array([v_kmh / 3.6]), "t_h": np.array([t_h])}, DT)[
            r157.name]

    assert rob(100.0, 1.61) > 0 > rob(100.0, 1.59)  # 1.6 s above 60 km/h
    assert rob(25.0, 1.21) > 0 > rob(25.0, 1.19)  # the 20 km/h row's 1.2 s
    assert rob(5.0, 0.1) > 0  # below the table's 7.2 km/h nothing is asked


def test_spec_options_and_files(tmp_path):
    found = requirements.collect(["G[5,60](t_h >= 1.9)", "floor=G(ttc >= 2)", "no_collision"], None)
    assert [r.name for r in found] == ["spec1", "floor", "no_collision"]
    assert found[2].column == "rob_no_collision"
    path = tmp_path / "r.toml"
    path.write_text('[requirement.gap]\nformula = "G(gap > 5)"\n[requirement.acc]\nuse = "iso15622_time_gap"\n')
    assert [(r.name, r.formula) for r in requirements.from_file(path)] == [("gap", "G(gap > 5)"),
                                                                          ("acc", "G(t_h >= 0.8)")]
    with pytest.raises(MjarlError, match="unique"):
        requirements.collect(["a=t_h > 1", "a=t_h > 2"], None)
    path.write_text('[requirement.gap]\nformula = "G(gap >> 5)"\n')
    with pytest.raises(stl.FormulaError, match="bad token '>' at position 7"):
        requirements.from_file(path)
