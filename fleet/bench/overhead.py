"""``fleet bench overhead``: the same scenario and seed over Zenoh (one process per node,
lockstep) and in process, the wall time of each and their ratio.

Each size runs ``fleet run`` twice, interleaved ``repeats`` times: ``--transport zenoh``
(the launcher, its router and one OS process per node) and ``--transport inproc`` (every
node in one process), on ``fleet bench scale``'s scenario (ch4-flock-30 at that size, the
start box scaled), without the recorder. Wall time is the run's own (from tick 0 to the
last; launching the processes is ``fleet bench scale``'s launch column); both runs give
the same ``trajectory_sha256``, which the report checks.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path
from typing import Any

from fleet.bench import footer, machine, ratio, say, sizes_text, spread
from fleet.bench.runtime import launch, scenario_file


def main(sizes: list[int], duration_s: float = 10.0, repeats: int = 3) -> dict[str, Any]:
    """Both transports at every size, interleaved; the report."""
    at_start = machine()
    walls: dict[int, dict[str, list[float]]] = {n: {"zenoh": [], "inproc": []} for n in sizes}
    hashes: dict[int, set[tuple[str, str]]] = {n: set() for n in sizes}
    with tempfile.TemporaryDirectory(prefix="bench-overhead-") as d:
        tmp = Path(d)
        for _ in range(repeats):
            for n in sizes:
                args = [str(scenario_file(tmp, n)), "--duration-s", repr(duration_s), "--seed", "0"]
                got = {t: launch(tmp, [*args, "--transport", t]) for t in ("zenoh", "inproc")}
                for t, x in got.items():
                    walls[n][t].append(x["wall_s"])
                hashes[n].add((got["zenoh"]["trajectory_sha256"], got["inproc"]["trajectory_sha256"]))
                say(f"  overhead {n}: zenoh {walls[n]['zenoh'][-1]:.2f} s, inproc {walls[n]['inproc'][-1]:.2f} s")
    rows = []
    for n in sizes:
        z, i = walls[n]["zenoh"], walls[n]["inproc"]
        rows.append(
            {
                "robots": n,
                "sim_s": duration_s,
                "zenoh_wall_s": spread(z),
                "inproc_wall_s": spread(i),
                "ratio_zenoh_over_inproc": ratio(statistics.median(z), statistics.median(i)),
                "same_trajectory": all(a == b for a, b in hashes[n]),
            }
        )
    return {
        "benchmark": "overhead",
        "command": f"fleet bench overhead --sizes {sizes_text(sizes)} --duration-s {duration_s:g} --repeats {repeats}",
        "params": {"sizes": sizes, "duration_s": duration_s, "repeats": repeats},
        "machine_at_start": at_start,
        "machine": machine(),
        "rows": rows,
    }


def render(report: dict[str, Any]) -> str:
    out = [
        "| robots | sim s | Zenoh wall s, median (min-max) | in-process wall s, median (min-max) | Zenoh / in-process | same trajectory |",
        "|---|---|---|---|---|---|",
    ]
    for r in report["rows"]:
        z, i = r["zenoh_wall_s"], r["inproc_wall_s"]
        out.append(
            f"| {r['robots']} | {r['sim_s']:g} | {z['median']:.2f} ({z['min']:.2f}-{z['max']:.2f}) "
            f"| {i['median']:.2f} ({i['min']:.2f}-{i['max']:.2f}) | {r['ratio_zenoh_over_inproc']:.2f} "
            f"| {'yes' if r['same_trajectory'] else 'NO'} |"
        )
    out.append("\n" + footer(report))
    return "\n".join(out)
