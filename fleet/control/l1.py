"""Inner loop: L1 adaptive output feedback per velocity channel, eqs. (4.12)-(4.17).

The linear parts (output predictor + adaptation, and the low-pass filter C(s)) are
discretised exactly for inputs held over one step ``h``; the projection operator
becomes a clip to the bound ``|sigma_hat| <= sigma_bound`` after each step. Exactness
is what lets a large adaptation gain run at a modest step size: the continuous
predictor/adaptation pair has poles at s^2 + m s + Gamma m = 0, which explicit Euler
would destabilise at ``h * sqrt(Gamma m) ~ 0.2``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class L1Params:
    """Design of one channel: M(s) = m/(s+m), C(s) = c/(s+c), gain Gamma, bound sigma_b."""

    m: float
    c: float
    gamma: float
    sigma_bound: float


class L1State(NamedTuple):
    v_hat: float = 0.0
    sigma_hat: float = 0.0
    u: float = 0.0  # output of C(s): the control applied over the step that follows
    v: float = 0.0  # measurement at the start of that step


@dataclass(frozen=True)
class L1Channel:
    """An L1 channel discretised at step ``h``; :meth:`step` is pure."""

    params: L1Params
    h: float
    phi: tuple[float, float, float, float]
    gam: tuple[float, float, float, float]
    c_decay: float

    @classmethod
    def design(cls, p: L1Params, h: float) -> "L1Channel":
        # d/dt [v_hat, sigma_hat] = A [v_hat, sigma_hat] + B [u, v]            (4.12), (4.13)
        #   v_hat' = -m v_hat + m (u + sigma_hat);  sigma_hat' = -Gamma (v_hat - v)
        a = np.array([[-p.m, p.m], [-p.gamma, 0.0]])
        b = np.array([[p.m, 0.0], [0.0, p.gamma]])
        big = np.zeros((4, 4))
        big[:2, :2] = a
        big[:2, 2:] = b
        e = expm(big * h)
        phi, gam = e[:2, :2], e[:2, 2:]
        return cls(p, h, tuple(map(float, phi.ravel())), tuple(map(float, gam.ravel())), math.exp(-p.c * h))

    def step(self, s: L1State, v: float, v_c: float) -> tuple[float, L1State]:
        """Take the new measurement ``v``, return the control to apply over the next step.

        The predictor and adaptation law are advanced over the step just ended with the
        input that was applied (``s.u``) and the mean of the measurements at its ends;
        the filter then takes the new estimate, so the measurement reaches the control
        in the same step (no extra sample of delay in the fast adaptation loop).
        """
        p00, p01, p10, p11 = self.phi
        g00, g01, g10, g11 = self.gam
        vm = 0.5 * (s.v + v)
        v_hat = p00 * s.v_hat + p01 * s.sigma_hat + g00 * s.u + g01 * vm  # (4.12)
        sig = p10 * s.v_hat + p11 * s.sigma_hat + g10 * s.u + g11 * vm  # (4.13)
        sb = self.params.sigma_bound
        sig = min(max(sig, -sb), sb)  # Proj(sigma_hat, -v_tilde): stay within |sigma| <= sigma_b
        u = self.c_decay * s.u + (1.0 - self.c_decay) * (v_c - sig)  # (4.14)
        return u, L1State(v_hat, sig, u, v)

    def init(self, v: float = 0.0) -> L1State:
        return L1State(v=v)


# ----------------------------------------------------------------------------- design checks


def h_tf(a: float, b: float, p: L1Params) -> tuple[np.ndarray, np.ndarray]:
    """H(s) = G M / (C G + (1 - C) M) for G = b/(s+a), as (num, den) polynomials  (4.15).

    Multiplying out: H(s) = b m (s + c) / (m s^2 + (m a + c b) s + c b m).
    """
    return np.array([b * p.m, b * p.m * p.c]), np.array([p.m, p.m * a + p.c * b, p.c * b * p.m])


def h_stable(a: float, b: float, p: L1Params) -> bool:
    """Condition (4.15): all poles of H in the open left half-plane."""
    _, den = h_tf(a, b, p)
    return bool(np.all(np.real(np.roots(den)) < 0.0))


def _canonical(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the controllable canonical form of a strictly proper ``num / den``, as
    :func:`scipy.signal.tf2ss` gives them (A's first row -den[1:] / den[0], B the first unit
    vector, C the numerator over den[0], padded in front)."""
    den = np.asarray(den, dtype=float)
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    n = len(den) - 1
    if len(num) > n:
        raise ValueError("impulse_response needs a strictly proper transfer function")
    a = np.zeros((n, n))
    a[0] = -den[1:] / den[0]
    a[1:, :-1] = np.eye(n - 1)
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    c = np.concatenate([np.zeros(n - len(num)), num / den[0]]).reshape(1, n)
    return a, b, c


def impulse_response(num: np.ndarray, den: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Impulse response of a strictly proper transfer function on the grid ``t``.

    Modal evaluation y(t) = C V exp(L t) V^-1 B of the controllable canonical form
    (vectorised over ``t``); falls back to :func:`scipy.signal.impulse` when the modes
    are (nearly) repeated.
    """
    a, b, c = _canonical(num, den)
    lam, vec = np.linalg.eig(a)
    if np.linalg.cond(vec) > 1e8:
        from scipy import signal  # here only: importing scipy.signal takes ~1 s (scipy.stats with it)

        return signal.impulse((num, den), T=t)[1]
    left = (c @ vec).ravel()
    right = np.linalg.solve(vec, b).ravel()
    return np.real(np.exp(np.outer(t, lam)) @ (left * right))


def l1_norm(num: np.ndarray, den: np.ndarray, n: int = 200_001) -> float:
    """L1 norm (integral of |impulse response|) of a strictly proper stable transfer function.

    Integrated over 40 time constants of the slowest pole, where the tail is below e^-40.
    """
    slow = float(np.min(-np.real(np.roots(den))))
    t = np.linspace(0.0, 40.0 / max(slow, 1e-6), n)
    return float(np.trapezoid(np.abs(impulse_response(num, den, t)), t))


@functools.lru_cache(maxsize=256)
def l1_condition(a: float, b: float, p: L1Params) -> float:
    """||H (1 - C)||_L1 of condition (4.16); the design needs this times L < 1.

    H (1 - C) = b m s / (m s^2 + (m a + c b) s + c b m).
    """
    _, den = h_tf(a, b, p)
    return l1_norm(np.array([b * p.m, 0.0]), den)


def reference_tf(a: float, b: float, p: L1Params) -> tuple[np.ndarray, np.ndarray]:
    """v_ref / v_c of the closed-loop reference system (4.17) for z = 0: H(s) C(s)."""
    num, den = h_tf(a, b, p)
    return np.polymul(num, [p.c]), np.polymul(den, [1.0, p.c])
