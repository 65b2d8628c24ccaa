"""Fan-out of the radio over Zenoh with and without spatial cells, at a fixed density.

    python benchmarks/bench_fanout.py [--sizes 10,30,100] [--duration-s 20] [--cell-m 8]

For each size, ``python launch.py`` runs ch4-flock-30 with the robot count changed and the
start box scaled to keep the density (bench_runtime.scenario_file), lockstep, no recorder,
twice: with the scenario's cells (``radio.cell_m``) and with ``cell_m = 0`` (every robot
subscribes to every robot). Both runs of a size must give the same trajectory hash: cells
change what is transported, never what a robot hears within radio range. Columns, per robot
and tick (20 Hz; simulator states go out at 10 Hz):

* received: simulator states the transport brought to the robot process (and it decoded);
* in range: those that passed the range gate (delivered + lost to the loss model), the
  lower bound any scheme must deliver;
* cell changes: cell subscribers declared or undeclared per robot per sim second;
* real-time factor of the lockstep run and robot CPU per robot per sim second.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_runtime import run, scenario_file  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,30,100")
    ap.add_argument("--duration-s", type=float, default=20.0)
    ap.add_argument("--cell-m", type=float, default=8.0)
    args = ap.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-fanout-") as d:
        tmp = Path(d)
        for n in sizes:
            base = scenario_file(tmp, n)
            got = {}
            for cell_m in (args.cell_m, 0.0):
                path = tmp / f"fanout-{n}-{cell_m:g}.toml"
                path.write_text(f'extends = "{base}"\n[radio]\ncell_m = {cell_m}\n')
                got[cell_m] = run(tmp, [str(path), "--duration-s", str(args.duration_s)])
                x = got[cell_m]
                print(f"  {n} robots, cell_m {cell_m:g}: {x['sims_received_per_robot_tick']:.1f} received/robot/tick, "
                      f"RTF {x['real_time_factor']:.2f}", file=sys.stderr)
            rows.append((n, got[args.cell_m], got[0.0]))
    print("| robots | received, cells | received, no cells | ratio | in range | cell changes /robot/s "
          "| RTF, cells | RTF, no cells | robot CPU s/sim s, cells | no cells | same trajectory |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n, c, a in rows:
        ticks = c["ticks_completed"] * n
        in_range = (c["radio_delivered"] + c["radio_dropped_loss"]) / ticks
        sim = c["duration_s"]
        print(f"| {n} | {c['sims_received_per_robot_tick']:.1f} | {a['sims_received_per_robot_tick']:.1f} "
              f"| {c['sims_received_per_robot_tick'] / a['sims_received_per_robot_tick']:.2f} | {in_range:.1f} "
              f"| {c['cell_changes_per_robot'] / sim:.2f} | {c['real_time_factor']:.2f} | {a['real_time_factor']:.2f} "
              f"| {c['cpu_s_robot_mean'] / sim:.3f} | {a['cpu_s_robot_mean'] / sim:.3f} "
              f"| {'yes' if c['trajectory_sha256'] == a['trajectory_sha256'] else 'NO'} |")
    print(f"\n{os.cpu_count()} CPUs; python benchmarks/bench_fanout.py --sizes {args.sizes} "
          f"--duration-s {args.duration_s:g} --cell-m {args.cell_m:g}")


if __name__ == "__main__":
    main()
