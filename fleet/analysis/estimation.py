"""How well the robots knew where they were: estimate vs truth, and the age of their fixes.

:func:`estimation_summary` takes a :class:`fleet.analysis.record.Record` (``est`` and ``truth``
arrays) and, when available, the fix ages the robots reported in their telemetry
(``Telemetry.fix_age_s``): a ``(ticks + 1, robots)`` array passed as ``fix_age`` or held
by the record as ``record.fix_age``. :class:`FixAgeTap` collects that array from the
messages of a run (``fleet.runtime.inproc.run(s, seed, on_tick=tap)``).
"""

from __future__ import annotations

import math

import numpy as np

from fleet.analysis.record import Record
from fleet.control.unicycle import wrap_array

STALE_AFTER_S = 0.25  # a robot whose newest fix is older than this is dead-reckoning


def estimation_summary(rec: Record, fix_age: np.ndarray | None = None, stale_after_s: float = STALE_AFTER_S) -> dict[str, float]:
    """Estimation error and fix-age statistics of a run (all robots, every tick after 0).

    Keys: ``est_pos_error_rms_m``, ``est_pos_error_p95_m``, ``est_pos_error_max_m``,
    ``est_heading_error_rms_rad``, ``est_heading_error_max_rad`` and, with fix ages,
    ``fix_age_mean_s``, ``fix_age_p95_s``, ``fix_age_max_s`` and ``dead_reckoning_fraction``
    (share of robot-ticks whose newest fix was older than ``stale_after_s``, or that had
    none yet). None of them for vehicles that report no pose estimate (they know their pose).
    """
    est, tru = rec.est[1:], rec.truth[1:]
    pos = np.linalg.norm(est[..., :2] - tru[..., :2], axis=-1).ravel()
    pos = pos[~np.isnan(pos)]
    if not pos.size:
        return {}
    head = np.abs(wrap_array(est[..., 2] - tru[..., 2])).ravel()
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
