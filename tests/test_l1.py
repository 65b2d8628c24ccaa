"""Inner loop (4.12)-(4.17): design conditions, convergence to the reference system, discretisation."""

import numpy as np
import pytest
from scipy import signal

from fleet.control import l1
from fleet.control.l1 import L1Channel, L1Params
from fleet.sim.plant import Channel, Disturbance

A, B = 0.2, 0.2  # G(s) = 0.2/(s + 0.2), Section 4.4
THESIS = L1Params(m=2.0, c=30.0, gamma=1e3, sigma_bound=50.0)
CHOSEN = L1Params(m=5.0, c=300.0, gamma=1e4, sigma_bound=100.0)


def _run(p: L1Params, h=0.005, T=6.0, a=A, b=B, dist=Disturbance(), v_c=lambda t: 1.0):
    ch, pl = L1Channel.design(p, h), Channel(a, b, 100.0, dist, h)
    s, v, out = ch.init(), 0.0, []
    t = np.arange(0.0, T, h)
    for tk in t:
        out.append(v)
        u, s = ch.step(s, v, v_c(tk))
        v, _ = pl.step(v, u, tk)
    return t, np.array(out), s


@pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")  # tf2ss on the leading zeros
def test_the_canonical_form_is_scipys():
    """:func:`l1._canonical` (what the impulse response is computed from, without importing
    scipy.signal) gives :func:`scipy.signal.tf2ss`'s matrices, for random strictly proper
    transfer functions of orders 1 to 4 (leading zeros in the numerator included)."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(1, 5))
        den = np.concatenate([[rng.uniform(0.5, 2.0)], rng.uniform(0.1, 3.0, n)])
        num = np.concatenate([[0.0] * int(rng.integers(0, 2)), rng.normal(size=int(rng.integers(1, n + 1)))])
        a, b, c, d = signal.tf2ss(num, den)
        got = l1._canonical(num, den)
        assert all(np.allclose(x, y, rtol=1e-12, atol=1e-12) for x, y in zip((a, b, c), got)) and not d.any()
    with pytest.raises(ValueError, match="strictly proper"):
        l1._canonical(np.array([1.0, 2.0]), np.array([1.0, 3.0]))


def test_h_matches_its_definition():
    """H = G M / (C G + (1 - C) M), evaluated pointwise on the imaginary axis."""
    num, den = l1.h_tf(A, B, THESIS)
    for w in (0.1, 1.0, 7.0, 50.0):
        s = 1j * w
        G, M, C = B / (s + A), THESIS.m / (s + THESIS.m), THESIS.c / (s + THESIS.c)
        assert np.polyval(num, s) / np.polyval(den, s) == pytest.approx(G * M / (C * G + (1 - C) * M))


def test_l1_norm_reference_value():
    # ||H(1-C)||_L1 for the thesis's values, cross-checked against scipy's impulse on a fine grid
    _, den = l1.h_tf(A, B, THESIS)
    t = np.linspace(0, 60, 600_001)
    _, y = signal.impulse(([B * THESIS.m, 0.0], den), T=t)
    ref = np.trapezoid(np.abs(y), t)
    assert l1.l1_condition(A, B, THESIS) == pytest.approx(ref, rel=1e-4)
    assert l1.l1_condition(A, B, THESIS) == pytest.approx(0.0834, abs=5e-4)
    assert l1.h_stable(A, B, THESIS) and l1.h_stable(A, B, CHOSEN)
    # (4.16) with L = 1 (z_v = sin(0.1 t) v): both designs satisfy it
    assert l1.l1_condition(A, B, CHOSEN) < 1.0


def test_slow_filter_makes_the_reference_system_slow_and_oscillatory():
    """With c_v = 3 (the printed value) the poles of H sit at |s| = 0.77 with damping 0.32."""
    _, den = l1.h_tf(A, B, L1Params(2.0, 3.0, 1e3, 50.0))
    poles = np.roots(den)
    assert np.all(np.abs(poles) < 1.0)
    assert -poles[0].real / abs(poles[0]) < 0.35


def test_response_approaches_the_reference_system_as_gamma_grows():
    p0 = THESIS
    t = np.arange(0.0, 6.0, 0.001)
    _, yref = signal.step(l1.reference_tf(A, B, p0), T=t)
    errs = []
    for gamma in (10.0, 100.0, 1000.0, 10000.0):
        _, v, _ = _run(L1Params(p0.m, p0.c, gamma, 50.0), h=0.001, T=6.0)
        errs.append(np.max(np.abs(v - yref)))
    assert all(a > b for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 0.01


def test_reference_approaches_M_as_c_grows():
    t = np.linspace(0, 4, 2001)
    _, ym = signal.step(([2.0], [1.0, 2.0]), T=t)
    errs = []
    for c in (30.0, 300.0, 3000.0):
        _, y = signal.step(l1.reference_tf(A, B, L1Params(2.0, c, 1e3, 50.0)), T=t)
        errs.append(np.max(np.abs(y - ym)))
    assert errs[0] > errs[1] > errs[2] and errs[2] < 0.01


def test_adaptation_rejects_the_thesis_disturbance():
    d = Disturbance(state_gain=1.0, freq_rps=0.1)  # z_v = sin(0.1 t) v
    t, v, _ = _run(CHOSEN, T=40.0, dist=d, v_c=lambda t: 1.0 + 0.5 * np.sin(0.3 * t))
    t_ref = np.arange(0.0, 40.0, 0.005)
    _, yref, _ = signal.lsim(l1.reference_tf(A, B, CHOSEN), 1.0 + 0.5 * np.sin(0.3 * t_ref), t_ref)
    late = t > 5.0
    assert np.max(np.abs(v[late] - yref[late])) < 0.02


def test_projection_keeps_sigma_within_its_bound():
    p = L1Params(2.0, 30.0, 1e4, 0.5)
    _, _, s = _run(p, T=3.0, dist=Disturbance(offset=5.0))
    assert abs(s.sigma_hat) <= 0.5


def test_discretisation_converges_at_second_order():
    """Halving h divides the error against a 0.2 ms reference by about 4."""
    t_ref, v_ref, _ = _run(CHOSEN, h=0.0002, T=3.0)
    errs = []
    for h in (0.005, 0.0025, 0.00125):
        t, v, _ = _run(CHOSEN, h=h, T=3.0)
        errs.append(np.max(np.abs(v - np.interp(t, t_ref, v_ref))))
    assert errs[0] / errs[1] > 3.0 and errs[1] / errs[2] > 3.0
    assert errs[0] < 0.08
