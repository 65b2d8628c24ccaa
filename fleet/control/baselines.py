"""Conventional inner loops the L1 design is compared against (Section 4.4).

Each class has the same pure interface as :class:`fleet.control.l1.L1Channel`:
``init() -> state`` and ``step(state, v, v_c) -> (u, state)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True)
class Proportional:
    """u = k_u (v_c - v): the design of Fig. 4.5, tuned for ideal integrators G = 1/s."""

    k: float

    def init(self) -> tuple[()]:
        return ()

    def step(self, s: tuple[()], v: float, v_c: float) -> tuple[float, tuple[()]]:
        return self.k * (v_c - v), s


class PIState(NamedTuple):
    integral: float = 0.0


@dataclass(frozen=True)
class PI:
    """PI loop placed on the nominal plant b/(s+a): closed-loop s^2 + 2 zeta wn s + wn^2.

    k_p = (2 zeta wn - a) / b, k_i = wn^2 / b. Exact for the nominal plant, detuned for
    any other; "high gain" is the same law with a larger ``wn``.
    """

    k_p: float
    k_i: float
    h: float

    @classmethod
    def place(cls, a: float, b: float, wn: float, zeta: float, h: float) -> "PI":
        return cls((2.0 * zeta * wn - a) / b, wn * wn / b, h)

    def init(self) -> PIState:
        return PIState()

    def step(self, s: PIState, v: float, v_c: float) -> tuple[float, PIState]:
        e = v_c - v
        return self.k_p * e + self.k_i * s.integral, PIState(s.integral + e * self.h)
