"""The compiled onboard loop (fleet/nodes/_onboard.c) equals the Python loop bit for bit.

Three levels: math.hypot's rounding (the one function the kernel re-derives instead of
calling the C library), one tick's onboard steps from arbitrary states (every field of
the state after it, compared as floats, i.e. bit for bit except for NaN), and whole runs
(their trajectory hashes), over the configurations the kernel covers: cascade or not, L1 or
ideal inner loop, complementary or Kalman estimator, actuator lags, gain changes, the flocking
law run every step or every few. The other configurations fall back to the Python loop.
"""

from __future__ import annotations

import math
import shutil
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fleet import scenario as sc
from fleet.control.baselines import PIState
from fleet.control.l1 import L1State
from fleet.nodes import onboard
from fleet.nodes.robot import RobotNode
from fleet.runtime import inproc
from fleet.sim import estimation
from fleet.sim.plant import PlantState

kernel = onboard.kernel()
needs_kernel = pytest.mark.skipif(kernel is None, reason="the compiled onboard loop is not built")


def test_the_kernel_is_built_where_a_compiler_is():
    """The install builds it wherever a C compiler is (as the README's install command does
    here): otherwise the benchmarks would silently measure the Python loop."""
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler on this machine: robots run the Python loop")
    assert kernel is not None


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


finite = st.floats(allow_nan=False, allow_infinity=False)
anyfloat = st.floats()


@needs_kernel
@given(anyfloat, anyfloat)
def test_hypot_rounds_as_math_hypot(x, y):
    a, b = kernel.hypot(x, y), math.hypot(x, y)
    assert (math.isnan(a) and math.isnan(b)) or _bits(a) == _bits(b)


@needs_kernel
@given(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.integers(-60, 60))
def test_hypot_rounds_as_math_hypot_at_every_scale(x, y, e):
    x, y = math.ldexp(x, e), math.ldexp(y, -e)
    assert _bits(kernel.hypot(x, y)) == _bits(math.hypot(x, y))


# ------------------------------------------------------------------ one tick

CONFIGS = {
    "l1-cascade": {},
    "no-cascade": {"flocking": {"cascade": False}},
    "ideal": {"inner": {"kind": "ideal"}},
    "kalman": {"positioning": {"filter": {"kind": "kalman"}}},
    "pi": {"inner": {"kind": "pi"}},
    "proportional": {"inner": {"kind": "proportional"}},
    "lag+gain": {
        "plant": {"v": {"lag_s": 0.08, "gain_change_at_s": 1.0, "gain_factor": 0.5}, "w": {"lag_s": 0.03}},
        "run": {"guidance_every": 3},
    },
}


def _node(over: dict, python: bool, monkeypatch: pytest.MonkeyPatch) -> RobotNode:
    monkeypatch.setenv(onboard.ENV, "python" if python else "c")
    s = sc.load("ch4-flock-30").replace(**over)
    node = RobotNode(s, 3, 0)
    assert (node.kernel is None) == python
    return node


def _state(node: RobotNode) -> list[float]:
    e = node.est
    vals = [*node.sim, node.v_s, node.w_s, node.v_c, node.w_c, node.u_v, node.u_w, *node.truth]
    for c in (node.cs_v, node.cs_w):
        vals += list(c) if c is not None else []
    vals += [*e[:12], *e.p, e.last_fix_t, e.rejected]
    for o in e.history:
        vals += list(o)
    return vals


pose = st.tuples(st.floats(-30, 30), st.floats(-30, 30), st.floats(-4, 4))
speed = st.floats(-3, 3)
neighbour = st.tuples(st.floats(-12, 12), st.floats(-12, 12), st.floats(-2, 2), st.floats(-2, 2), st.floats(-0.4, 0.0))


@needs_kernel
@pytest.mark.parametrize("config", sorted(CONFIGS))
@given(
    truth=pose,
    vw=st.tuples(speed, speed, speed, speed),
    sim=pose,
    est=pose,
    l1=st.tuples(*[st.floats(-5, 5)] * 8),
    nb=st.lists(neighbour, max_size=8),
    target=st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-1, 1), st.floats(-1, 1), st.floats(-0.3, 0.0)),
    t0=st.floats(0.0, 3.0),
)
def test_one_tick_equals_the_python_loop(config, truth, vw, sim, est, l1, nb, target, t0):
    monkeypatch = pytest.MonkeyPatch()
    try:
        nodes = [_node(CONFIGS[config], python, monkeypatch) for python in (True, False)]
    finally:
        monkeypatch.undo()
    x, y, th = truth
    rel = [(x + dx, y + dy, vx, vy, t0 + dt) for dx, dy, vx, vy, dt in nb]  # neighbours around it
    tg = (x + target[0], y + target[1], target[2], target[3], t0 + target[4], 1.0, 0.3)
    for n in nodes:
        n.truth = PlantState(x, y, th, vw[0], vw[1], vw[2], vw[3])
        n.sim = (sim[0] + x, sim[1] + y, sim[2])
        n.est = estimation.init(t0, est[0] * 0.1 + x, est[1] * 0.1 + y, est[2] * 0.1 + th, n.est_p)
        if isinstance(n.cs_v, L1State):
            n.cs_v, n.cs_w = L1State(*l1[:4]), L1State(*l1[4:])
        elif isinstance(n.cs_v, PIState):
            n.cs_v, n.cs_w = PIState(l1[0]), PIState(l1[4])
        for _ in range(3):  # two ticks in a row: the second starts from the first's state
            n._steps(t0, rel, tg)
    py, c = (_state(n) for n in nodes)
    assert len(py) == len(c)
    assert [_bits(v) for v in py] == [_bits(v) for v in c]


# ------------------------------------------------------------------ whole runs


@needs_kernel
@pytest.mark.parametrize(
    "name,over",
    [
        ("ch4-flock-30", {"run": {"duration_s": 8.0}}),
        ("testbed", {}),
        ("ch4-flock-30", {"run": {"duration_s": 4.0, "robots": 12}, "flocking": {"cascade": False}}),
        ("ch4-turn-20", {"run": {"duration_s": 6.0}, "inner": {"kind": "ideal"}}),
        ("ch4-naive-30", {"run": {"duration_s": 6.0}}),
    ],
)
def test_a_run_has_the_same_trajectory_either_way(name, over, monkeypatch):
    hashes = []
    for choice in ("python", "c"):
        monkeypatch.setenv(onboard.ENV, choice)
        hashes.append(inproc.run_metrics(name, over, 0)["trajectory_sha256"])
    assert hashes[0] == hashes[1]


def test_other_configurations_run_the_python_loop(monkeypatch):
    monkeypatch.setenv(onboard.ENV, "auto")
    s = sc.load("ch4-flock-30")
    assert RobotNode(s.replace(inner={"kind": "l1-piecewise", "period_s": 0.01}), 0, 0).kernel is None
    assert RobotNode(s.replace(inner={"kind": "pi", "period_s": 0.01}), 0, 0).kernel is None  # sampled
    assert RobotNode(s.replace(inner={"kind": "pi", "sense_period_s": 0.01}), 0, 0).kernel is None  # sensed
    assert RobotNode(s.replace(inner={"kind": "pi"}), 0, 0).kernel is not None
    monkeypatch.setenv(onboard.ENV, "python")
    assert RobotNode(s, 0, 0).kernel is None


def test_a_bad_choice_is_an_error(monkeypatch):
    monkeypatch.setenv(onboard.ENV, "fast")
    with pytest.raises(ValueError, match="FLEET_ONBOARD='fast'"):
        onboard.kernel()
