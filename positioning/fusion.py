"""The fusion center's arithmetic: merge the detections of one vehicle by several cameras.

Detections of the same vehicle whose capture times lie within the sync tolerance are one
observation seen by overlapping cameras. They are merged noise-weighted (inverse
variance, the information form of a Kalman update with no prior):

    x = sum(x_i / s_i^2) / sum(1 / s_i^2),     s^2 = 1 / sum(1 / s_i^2),

heading likewise on the wrapped differences to the first detection, capture time with
the position weights. Detections that disagree beyond ``gate`` standard deviations (a
marker mix-up in one camera) are not averaged: the one nearest the vehicle's previous
fused pose (or, without one, the most precise) is kept with those consistent with it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from fleet.control.unicycle import wrap


class Detection(NamedTuple):
    ready_t: float  # when it reaches the fusion center
    capture_t: float
    camera: int
    robot_id: int  # the id the image processing read off the marker
    x: float
    y: float
    theta: float
    sigma_pos: float
    sigma_theta: float


class Fused(NamedTuple):
    robot_id: int
    capture_t: float
    x: float
    y: float
    theta: float
    sigma_pos: float
    sigma_theta: float
    cameras: int  # bit mask


def _consistent(a: Detection, b: Detection, gate: float) -> bool:
    d2 = (a.x - b.x) ** 2 + (a.y - b.y) ** 2
    return d2 <= gate * gate * (a.sigma_pos**2 + b.sigma_pos**2 + 1e-12)


def fuse(dets: list[Detection], prior: tuple[float, float] | None = None, gate: float = 5.0) -> tuple[Fused, bool]:
    """Merge one vehicle's simultaneous detections; returns ``(fused, conflict)``."""
    conflict = False
    if len(dets) > 1 and not all(_consistent(a, b, gate) for i, a in enumerate(dets) for b in dets[i + 1:]):
        conflict = True
        if prior is not None:
            best = min(dets, key=lambda d: ((d.x - prior[0]) ** 2 + (d.y - prior[1]) ** 2, d.camera))
        else:
            best = min(dets, key=lambda d: (d.sigma_pos, d.camera))
        dets = [d for d in dets if d is best or _consistent(best, d, gate)]
    if len(dets) == 1:
        d = dets[0]
        return Fused(d.robot_id, d.capture_t, d.x, d.y, wrap(d.theta), d.sigma_pos, d.sigma_theta, 1 << d.camera), conflict
    wp = [1.0 / max(d.sigma_pos, 1e-9) ** 2 for d in dets]
    wt = [1.0 / max(d.sigma_theta, 1e-9) ** 2 for d in dets]
    sp, st = sum(wp), sum(wt)
    ref = dets[0].theta
    x = sum(w * d.x for w, d in zip(wp, dets)) / sp
    y = sum(w * d.y for w, d in zip(wp, dets)) / sp
    th = ref + sum(w * wrap(d.theta - ref) for w, d in zip(wt, dets)) / st
    tc = dets[0].capture_t
    if any(d.capture_t != tc for d in dets):
        tc = sum(w * d.capture_t for w, d in zip(wp, dets)) / sp
    mask = 0
    for d in dets:
        mask |= 1 << d.camera
    return Fused(dets[0].robot_id, tc, x, y, wrap(th), 1.0 / math.sqrt(sp), 1.0 / math.sqrt(st), mask), conflict
