"""The target as a node: publishes its state once per tick.

It drives the scenario's predefined path (:mod:`target.path`; its turn rate in ``w``, which
only the weaving path has), or, with
``target.process_noise_psd_m2ps3 > 0``, the constant-velocity model with white-noise
acceleration of (3.2), ``xi_{k+1} = F xi_k + w_k``, sampled at the tick from its own seeded
stream (:func:`fleet.sim.streams.target_noise`).
"""

from __future__ import annotations

import math

from fleet.scenario import Scenario
from fleet.sim import double_integrator as di
from fleet.sim import streams
from fleet.wire import messages as m
from target.path import rates_at, state_at


class TargetNode:
    kind = "target"
    name = "target"
    subscriptions: tuple[str, ...] = ()

    def __init__(self, s: Scenario, seed: int = 0):
        self.s = s
        spec = s.target
        self.noise = di.TargetParams(spec.process_noise_psd_m2ps3) if spec.process_noise_psd_m2ps3 > 0 else None
        if self.noise is not None:
            v = spec.speed_mps
            self.rng = streams.target_noise(seed)
            self.xi = di.target_init(spec.start_xy_m, [v * math.cos(spec.heading_rad), v * math.sin(spec.heading_rad)])

    def initial(self) -> m.TargetState:
        x, y, th, v = state_at(self.s.target, 0.0)
        return m.TargetState(0, 0.0, x, y, th, v, rates_at(self.s.target, 0.0)[1])

    def tick(self, k: int, inbox: list[m.Message]) -> list[m.Message]:
        t1 = (k + 1) * self.s.run.tick_s
        w = 0.0
        if self.noise is None:
            x, y, th, v = state_at(self.s.target, t1)
            w = rates_at(self.s.target, t1)[1]
        else:  # (3.2)
            self.xi = di.target_step(self.xi, self.noise, self.s.run.tick_s, self.rng)
            x, y, vx, vy = (float(c) for c in self.xi)
            th, v = math.atan2(vy, vx), math.hypot(vx, vy)
        return [m.TargetState(k + 1, t1, x, y, th, v, w)]

    def finish(self) -> list[m.Message]:
        return []
