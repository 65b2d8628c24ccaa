"""A simple positioning service: every robot's pose, at a fixed rate, noisy and late.

It hears the robots' ground truth (an emulation topic), captures all of them at each
frame time, adds Gaussian position and heading noise, and publishes the batch once the
processing latency has elapsed. Latency is quantised to ticks; the shortest path
(truth -> service -> robot) takes one tick.
"""

from __future__ import annotations


import numpy as np

from fleet import keys
from fleet import messages as m
from fleet.control.unicycle import wrap
from fleet.scenario import Scenario


class PositioningNode:
    kind = "positioning"
    name = "positioning"
    subscriptions = (keys.ROBOT_TRUTH,)

    def __init__(self, s: Scenario, seed: int = 0):
        self.s = s
        self.rng = np.random.default_rng([seed, 0xCA3E7A])
        tick = s.run.tick_s
        self.frame_every = max(1, int(round(1.0 / (s.positioning.rate_hz * tick))))
        self.delay_ticks = max(0, int(round(s.positioning.latency_s / tick)) - 1)
        self.queue: list[tuple[int, m.PoseFixes]] = []

    def tick(self, k: int, inbox: list[m.Message]) -> list[m.Message]:
        p = self.s.positioning
        t = k * self.s.run.tick_s
        if k % self.frame_every == 0:
            truths = sorted((msg for msg in inbox if isinstance(msg, m.Truth)), key=lambda r: r.robot_id)
            if truths:
                n = len(truths)
                noise = self.rng.standard_normal((n, 3)) * (p.pos_noise_m, p.pos_noise_m, p.heading_noise_rad)
                fixes = tuple(
                    (r.robot_id, r.x + float(e[0]), r.y + float(e[1]), wrap(r.theta + float(e[2])))
                    for r, e in zip(truths, noise)
                )
                self.queue.append((k + self.delay_ticks, m.PoseFixes(k, t, t, fixes)))
        out = []
        while self.queue and self.queue[0][0] <= k:
            _, msg = self.queue.pop(0)
            out.append(m.PoseFixes(k + 1, (k + 1) * self.s.run.tick_s, msg.capture_t_s, msg.fixes))
        return out

    def finish(self) -> list[m.Message]:
        return []



