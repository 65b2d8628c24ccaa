"""How well the robots knew where they were: estimate vs truth, and the age of their fixes.

:func:`estimation_summary` takes a :class:`fleet.record.Record` (``est`` and ``truth``
arrays) and, when available, the fix ages the robots reported in their telemetry
(``Telemetry.fix_age_s``): a ``(ticks + 1, robots)`` array passed as ``fix_age`` or held
by the record as ``record.fix_age``. :class:`FixAgeTap` collects that array from the
messages of a run (``fleet.inproc.run(s, seed, on_tick=tap)``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fleet import messages as m
from fleet.record import Record
from positioning.messages import PositioningStats

STALE_AFTER_S = 0.25  # a robot whose newest fix is older than this is dead-reckoning


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def estimation_summary(rec: Record, fix_age: np.ndarray | None = None, stale_after_s: float = STALE_AFTER_S) -> dict[str, float]:
    """Estimation error and fix-age statistics of a run (all robots, every tick after 0).

    Keys: ``est_pos_error_rms_m``, ``est_pos_error_p95_m``, ``est_pos_error_max_m``,
    ``est_heading_error_rms_rad``, ``est_heading_error_max_rad`` and, with fix ages,
    ``fix_age_mean_s``, ``fix_age_p95_s``, ``fix_age_max_s`` and ``dead_reckoning_fraction``
    (share of robot-ticks whose newest fix was older than ``stale_after_s``, or that had
    none yet).
    """
    est, tru = rec.est[1:], rec.truth[1:]
    pos = np.linalg.norm(est[..., :2] - tru[..., :2], axis=-1).ravel()
    pos = pos[~np.isnan(pos)]
    head = np.abs(_wrap(est[..., 2] - tru[..., 2])).ravel()
    head = head[~np.isnan(head)]
    nan = math.nan
    out: dict[str, float] = {
        "est_pos_error_rms_m": float(np.sqrt(np.mean(pos**2))) if pos.size else nan,
        "est_pos_error_p95_m": float(np.percentile(pos, 95)) if pos.size else nan,
        "est_pos_error_max_m": float(pos.max()) if pos.size else nan,
        "est_heading_error_rms_rad": float(np.sqrt(np.mean(head**2))) if head.size else nan,
        "est_heading_error_max_rad": float(head.max()) if head.size else nan,
    }
    if fix_age is None:
        fix_age = getattr(rec, "fix_age", None)
    if fix_age is not None:
        a = np.asarray(fix_age, dtype=float)[1:].ravel()
        a = a[~np.isnan(a)]
        valid = a[a >= 0]  # -1: no fix yet
        out["fix_age_mean_s"] = float(valid.mean()) if valid.size else nan
        out["fix_age_p95_s"] = float(np.percentile(valid, 95)) if valid.size else nan
        out["fix_age_max_s"] = float(valid.max()) if valid.size else nan
        out["dead_reckoning_fraction"] = float(np.mean((a < 0) | (a > stale_after_s))) if a.size else nan
    return out


class FixAgeTap:
    """An ``on_tick`` callback that keeps every robot's reported fix age, tick by tick.

    ``tap.fix_age[k, i]`` is robot ``i``'s ``Telemetry.fix_age_s`` at tick ``k`` (NaN if
    not reported); ``tap.stats`` the service's last :class:`PositioningStats`.
    """

    def __init__(self, ticks: int, robots: int):
        self.fix_age = np.full((ticks + 1, robots), np.nan)
        self.stats: PositioningStats | None = None

    def __call__(self, k: int, msgs: list[Any]) -> None:
        self.observe(msgs)

    def observe(self, msgs: list[Any]) -> None:
        T = self.fix_age.shape[0]
        for msg in msgs:
            if isinstance(msg, m.Telemetry) and msg.tick < T:
                self.fix_age[msg.tick, msg.robot_id] = msg.fix_age_s
            elif isinstance(msg, PositioningStats):
                self.stats = msg
