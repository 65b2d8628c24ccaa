"""Multi-process runtime over Zenoh: real-time factor, per-process cost, launch time.

    python benchmarks/bench_runtime.py [--sizes 10,30,60,100] [--clocks lockstep,realtime]
                                       [--duration-s 20] [--check-equivalence]

Each size runs ``python launch.py`` (one OS process per robot, plus target, positioning
and the launcher, which is also the Zenoh router) on ch4-flock-30 with the robot count
changed and the start box scaled to keep the density, at the scenario's rates (20 Hz
control ticks, 10 Hz radio), without the recorder. Columns:

* real-time factor: sim seconds per wall second, from the first tick to the last
  (lockstep: as fast as the CPUs allow; realtime: 1.00 when every tick keeps its deadline);
* deadline misses: realtime ticks that ended after the next tick was due (all processes);
* launch to first tick: from the launcher's start (after the command line has loaded the
  scenario) to tick 0, i.e. forking every node, connecting, subscribing;
* per robot process: CPU seconds per sim second (1.0 = one core busy), the share of its
  wall time inside ``tick()``, peak RSS and PSS (shared pages split among the processes);
* launcher: CPU per sim second from tick 0 on (the router's threads included);
* load avg: the machine's 1-minute load average at the end of the run (this run's own
  processes included; anything well above the process count means other work competed).

``--check-equivalence`` also runs the acceptance size (10 robots, 20 s, 20 % loss, 50 ms
latency) and compares its trajectory hash with ``--transport inproc``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def scenario_file(tmp: Path, n: int) -> Path:
    half = 20.0 * math.sqrt(n / 30.0)
    path = tmp / f"bench-{n}.toml"
    path.write_text(f'extends = "ch4-flock-30"\n[run]\nname = "bench-{n}"\nrobots = {n}\n'
                    f"[arena]\ninit_x_m = [{-half}, {half}]\ninit_y_m = [{-half}, {half}]\n")
    return path


def run(tmp: Path, args: list[str]) -> dict:
    out = tmp / f"summary-{time.monotonic_ns()}.json"
    cmd = [sys.executable, str(ROOT / "launch.py"), *args, "--no-record", "--summary-json", str(out),
           "--out", str(tmp / f"run-{time.monotonic_ns()}")]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
    if r.returncode != 0:
        raise SystemExit(f"launcher failed ({r.returncode}): {r.stderr[-2000:]}")
    return json.loads(out.read_text())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,30,60,100")
    ap.add_argument("--clocks", default="lockstep,realtime")
    ap.add_argument("--duration-s", type=float, default=20.0)
    ap.add_argument("--check-equivalence", action="store_true")
    args = ap.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    clocks = args.clocks.split(",")
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-runtime-") as d:
        tmp = Path(d)
        if args.check_equivalence:
            common = ["ch4-flock-30", "--robots", "10", "--duration-s", "20", "--loss", "0.2", "--latency-ms", "50"]
            z = run(tmp, common)
            i = run(tmp, common + ["--transport", "inproc"])
            same = z["trajectory_sha256"] == i["trajectory_sha256"]
            print(f"equivalence (10 robots, 20 s, loss 0.2, latency 50 ms): zenoh {z['trajectory_sha256'][:16]} "
                  f"inproc {i['trajectory_sha256'][:16]} -> {'identical' if same else 'DIFFERENT'}\n")
        for clock in clocks:
            for n in sizes:
                summ = run(tmp, [str(scenario_file(tmp, n)), "--duration-s", str(args.duration_s), "--clock", clock])
                summ["load_1min"] = os.getloadavg()[0]
                rows.append((clock, n, summ))
                print(f"  {clock} {n}: RTF {summ['real_time_factor']:.2f}", file=sys.stderr)
    print("| clock | robots | processes | real-time factor | deadline misses | max lateness ms | launch to first tick s "
          "| robot CPU s/sim s | robot in tick() | robot RSS MB | robot PSS MB | launcher CPU s/sim s | crashed | load avg |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for clock, n, x in rows:
        sim = x["duration_s"]
        wall = x["wall_s"]
        busy = x["compute_s_robot_mean"] / wall if wall > 0 else math.nan
        miss = f"{x['deadline_misses']} ({100 * x['deadline_miss_rate']:.1f} %)" if clock == "realtime" else "-"
        late = f"{x['max_lateness_ms']:.0f}" if clock == "realtime" else "-"
        print(f"| {clock} | {n} | {x['processes'] + 1} | {x['real_time_factor']:.2f} | {miss} | {late} "
              f"| {x['time_to_first_tick_s']:.2f} | {x['cpu_s_robot_mean'] / sim:.3f} | {100 * busy:.0f} % "
              f"| {x['rss_mb_robot_mean']:.0f} | {x['pss_mb_robot_mean']:.1f} | {x['cpu_s_launcher_run'] / sim:.2f} "
              f"| {x['robots_crashed']} | {x['load_1min']:.1f} |")
    print(f"\n{os.cpu_count()} CPUs; python benchmarks/bench_runtime.py --sizes {args.sizes} --clocks {args.clocks} "
          f"--duration-s {args.duration_s:g}{' --check-equivalence' if args.check_equivalence else ''}")


if __name__ == "__main__":
    main()
