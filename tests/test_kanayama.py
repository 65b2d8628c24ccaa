"""Outer loop (4.7)-(4.9): Lemma 2's Lyapunov function decreases with ideal velocity tracking."""

import math

import numpy as np
import pytest

from fleet.control import kanayama as K
from fleet.control.unicycle import arc, wrap

P = K.KanayamaParams(1.0, 1.0, 1.0)


def _closed_loop(pose, sim, vs_of_t, ws_of_t, p, h=1e-3, T=10.0, with_vs_factor=True):
    """Robot follows (v_c, w_c) exactly (u = u_c); returns V_1 along the trajectory."""
    x, y, th = pose
    xs, ys, ths = sim
    out = []
    for k in range(int(T / h)):
        t = k * h
        vs, ws = vs_of_t(t), ws_of_t(t)
        xe, ye, the = K.error(x, y, th, xs, ys, ths)
        out.append(K.lyapunov(xe, ye, the, p))
        if with_vs_factor:
            v, w = K.command(xe, ye, the, vs, ws, p)
        else:  # the extracted text's form, without v_s in w_c
            v, w = p.k_x * xe + vs * math.cos(the), ws + p.k_y * ye + p.k_theta * math.sin(the)
        x, y, th = arc(x, y, th, v, w, h)
        xs, ys, ths = arc(xs, ys, ths, vs, ws, h)
    return np.array(out)


def test_error_is_expressed_in_the_robot_frame():
    xe, ye, the = K.error(1.0, 1.0, math.pi / 2, 1.0, 3.0, math.pi / 2 + 0.1)
    assert (xe, ye, the) == pytest.approx((2.0, 0.0, 0.1))


@pytest.mark.parametrize("seed", range(8))
def test_lyapunov_non_increasing_from_random_errors(seed):
    rng = np.random.default_rng(seed)
    pose = (0.0, 0.0, 0.0)
    sim = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-2.5, 2.5))
    p = K.KanayamaParams(*rng.uniform(0.5, 3.0, 3))
    v0, w0 = rng.uniform(0.3, 2.0), rng.uniform(-1, 1)
    V = _closed_loop(pose, sim, lambda t: v0 + 0.2 * math.sin(t), lambda t: w0 * math.cos(0.5 * t), p)
    # dV1/dt = -k_x x_e^2 - (k_th/k_y) v_s sin^2 th_e <= 0: allow only integration round-off
    assert np.all(np.diff(V) <= 1e-9 * (1 + V[:-1]))
    assert V[-1] < 0.2 * V[0]


def test_without_the_vs_factor_the_lyapunov_function_can_increase():
    # the extracted text's w_c = w_s + k_y y_e + k_th sin th_e: the cross term no longer cancels
    V = _closed_loop((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), lambda t: 0.3, lambda t: 0.0, P, T=2.0, with_vs_factor=False)
    assert np.max(np.diff(V)) > 1e-6


def test_wrap_range():
    for a in np.linspace(-20, 20, 401):
        w = wrap(a)
        assert -math.pi < w <= math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
