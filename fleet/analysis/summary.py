"""The end-of-run summary: a fixed set of keys, printed as a table or written as JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from fleet.analysis import metrics
from fleet.analysis.record import Record
from fleet.scenario import faults


def summary(
    rec: Record, *, transport: str, clock: str, seed: int, wall_s: float, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The run's head (scenario, robots, seed, transport, clock, duration), every metric of
    :func:`fleet.analysis.metrics.compute`, the wall time and real-time factor, then ``extra``."""
    s = rec.s
    out: dict[str, Any] = {
        "scenario": s.name,
        "robots": s.run.robots,
        "seed": seed,
        "transport": transport,
        "clock": clock,
        "duration_s": s.run.duration_s,
    }
    out.update(metrics.compute(rec))
    if s.faults:  # the schedule, each fault with the tick it acts from
        sched = faults.schedule(s)
        out["faults"] = [f"{spec} (tick {f.start})" for f, spec in zip(sched.faults, sched.specs)]
    out["wall_s"] = wall_s
    out["real_time_factor"] = s.run.duration_s / wall_s if wall_s > 0 else math.inf
    out.update(extra or {})
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isinf(v) or math.isnan(v):
            return str(v)
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def table(summ: dict[str, Any]) -> str:
    width = max(len(k) for k in summ)
    return "\n".join(f"  {k:<{width}}  {_fmt(v)}" for k, v in summ.items())


def write_json(summ: dict[str, Any], path: str | Path) -> None:
    def clean(v: Any) -> Any:
        return None if isinstance(v, float) and not math.isfinite(v) else v

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps({k: clean(v) for k, v in summ.items()}, indent=2) + "\n")
