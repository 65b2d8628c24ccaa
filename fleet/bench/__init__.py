"""The benchmarks layer: ``fleet bench`` (:mod:`fleet.cli.bench`, the thin argparse shell
over it). It sits beside the CLI, may use every layer below (scenarios, the in-process and
multi-process runtimes, the analysis and the recorder), and nothing in those layers imports
it. One module per benchmark (:mod:`~fleet.bench.inproc`, :mod:`~fleet.bench.runtime` for
``fleet bench scale``, :mod:`~fleet.bench.fanout`, :mod:`~fleet.bench.recorder`,
:mod:`~fleet.bench.claims`), each with a typed ``main(...)`` that does the measurements and
returns the report as a JSON-ready dict, and a ``render(report)`` that gives the markdown
table the command prints; progress lines go to stderr.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
from typing import Any


def say(text: str) -> None:
    """A progress line on stderr."""
    print(text, file=sys.stderr, flush=True)


def ratio(a: float, b: float) -> float:
    """``a / b``, NaN when ``b`` is 0 (written as null in the JSON report)."""
    return a / b if b else math.nan


def sizes_text(xs: list[int]) -> str:
    """``[10, 30]`` -> ``"10,30"``, as the command line takes it."""
    return ",".join(str(x) for x in xs)


def jsonable(v: Any) -> Any:
    """``v`` with every non-finite float replaced by None (strict JSON)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    return v


def spread(xs: list[float]) -> dict[str, Any]:
    """Median, min and max of repeated measurements (and the values themselves)."""
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "values": list(xs)}


def machine() -> dict[str, Any]:
    """The core count and the 1-, 5- and 15-minute load averages now (every report has them:
    the machine is shared, so absolute numbers are taken under whatever load it had)."""
    return {"cpus": os.cpu_count(), "load_avg": list(os.getloadavg())}
