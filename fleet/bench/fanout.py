"""``fleet bench fanout``: fan-out of the radio over Zenoh with and without spatial cells, at
a fixed density.

For each size, ``fleet run`` runs ch4-flock-30 with the robot count changed and the start
box scaled to keep the density (:func:`fleet.bench.runtime.scenario_file`), lockstep, no
recorder, twice: with cells of ``cell_m`` (``radio.cell_m``) and with ``cell_m = 0`` (every
robot subscribes to every robot). Both runs of a size must give the same trajectory hash:
cells change what is transported, never what a robot hears within radio range. Columns, per
robot and tick (20 Hz; simulator states go out at 10 Hz):

* received: simulator states the transport brought to the robot process (and it decoded);
* in range: those that passed the range gate (delivered + lost to the loss model), the
  lower bound any scheme must deliver;
* cell changes: cell subscribers declared or undeclared per robot per sim second;
* real-time factor of the lockstep run and robot CPU per robot per sim second.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

from fleet.bench import footer, ratio, say, sizes_text
from fleet.bench.runtime import launch, scenario_file

# the summary fields the table uses, kept in the report as they were measured
FIELDS = (
    "duration_s",
    "ticks_completed",
    "sims_received_per_robot_tick",
    "radio_delivered",
    "radio_dropped_loss",
    "cell_changes_per_robot",
    "real_time_factor",
    "cpu_s_robot_mean",
    "trajectory_sha256",
)


def main(sizes: list[int], duration_s: float = 20.0, cell_m: float = 8.0) -> dict[str, Any]:
    """Run every size with cells and without; the report."""
    rows = []
    strays = 0
    with tempfile.TemporaryDirectory(prefix="bench-fanout-") as d:
        tmp = Path(d)
        for n in sizes:
            base = scenario_file(tmp, n)
            got = []
            for cm in (cell_m, 0.0):
                path = tmp / f"fanout-{n}-{cm:g}.toml"
                path.write_text(f'extends = "{base}"\n[radio]\ncell_m = {cm}\n')
                x = launch(tmp, [str(path), "--duration-s", str(duration_s)])
                strays += x["stray_processes"]
                got.append({"cell_m": cm, **{k: x.get(k) for k in FIELDS}})
                say(
                    f"  {n} robots, cell_m {cm:g}: {x['sims_received_per_robot_tick']:.1f} received/robot/tick, "
                    f"RTF {x['real_time_factor']:.2f}"
                )
            rows.append(row(n, got[0], got[1]))
    return {
        "benchmark": "fanout",
        "command": f"fleet bench fanout --sizes {sizes_text(sizes)} --duration-s {duration_s:g} --cell-m {cell_m:g}",
        "cpus": os.cpu_count(),
        "params": {"sizes": sizes, "duration_s": duration_s, "cell_m": cell_m},
        "rows": rows,
        "stray_processes": strays,
    }


def row(n: int, c: dict[str, Any], a: dict[str, Any]) -> dict[str, Any]:
    """One table row: both runs' fields (``c`` with cells, ``a`` all-to-all) and what the table derives."""
    sim = c["duration_s"]
    return {
        "robots": n,
        "cells": c,
        "no_cells": a,
        "received_cells": c["sims_received_per_robot_tick"],
        "received_no_cells": a["sims_received_per_robot_tick"],
        "received_ratio": ratio(c["sims_received_per_robot_tick"], a["sims_received_per_robot_tick"]),
        "in_range_per_robot_tick": ratio(c["radio_delivered"] + c["radio_dropped_loss"], c["ticks_completed"] * n),
        "cell_changes_per_robot_s": c["cell_changes_per_robot"] / sim,
        "rtf_cells": c["real_time_factor"],
        "rtf_no_cells": a["real_time_factor"],
        "robot_cpu_per_sim_s_cells": c["cpu_s_robot_mean"] / sim,
        "robot_cpu_per_sim_s_no_cells": a["cpu_s_robot_mean"] / a["duration_s"],
        "same_trajectory": c["trajectory_sha256"] == a["trajectory_sha256"],
    }


def render(report: dict[str, Any]) -> str:
    out = [
        "| robots | received, cells | received, no cells | ratio | in range | cell changes /robot/s "
        "| RTF, cells | RTF, no cells | robot CPU s/sim s, cells | no cells | same trajectory |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["rows"]:
        out.append(
            f"| {r['robots']} | {r['received_cells']:.1f} | {r['received_no_cells']:.1f} | {r['received_ratio']:.2f} "
            f"| {r['in_range_per_robot_tick']:.1f} | {r['cell_changes_per_robot_s']:.2f} | {r['rtf_cells']:.2f} "
            f"| {r['rtf_no_cells']:.2f} | {r['robot_cpu_per_sim_s_cells']:.3f} | {r['robot_cpu_per_sim_s_no_cells']:.3f} "
            f"| {'yes' if r['same_trajectory'] else 'NO'} |"
        )
    out.append("\n" + footer(report))
    return "\n".join(out)
