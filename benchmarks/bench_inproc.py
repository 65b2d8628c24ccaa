"""In-process fleet throughput: robot-ticks per second for 30 and 100 robots.

    python benchmarks/bench_inproc.py [--repeats 3] [--duration-s 10]

The same scenario (ch4-flock-30 with the robot count changed and the start box scaled to
keep the density) runs for each size, `--repeats` times, interleaved; the table shows the
median wall time, robot-ticks/s (one tick = 50 ms of one robot: 10 onboard steps) and the
per-robot cost ratio against 30 robots.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fleet import inproc, scenario  # noqa: E402


def fleet(n: int, duration_s: float) -> scenario.Scenario:
    s = scenario.load("ch4-flock-30")
    half = 20.0 * math.sqrt(n / 30.0)
    return s.replace(run={"robots": n, "duration_s": duration_s}, arena={"init_x_m": [-half, half], "init_y_m": [-half, half]})


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--sizes", default="30,100")
    args = ap.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    walls: dict[int, list[float]] = {n: [] for n in sizes}
    cpus: dict[int, list[float]] = {n: [] for n in sizes}
    for _ in range(args.repeats):
        for n in sizes:
            s = fleet(n, args.duration_s)
            t0, c0 = time.perf_counter(), time.process_time()
            inproc.run(s, 0)
            walls[n].append(time.perf_counter() - t0)
            cpus[n].append(time.process_time() - c0)
    base = sizes[0]
    base_cost = statistics.median(cpus[base]) / base
    print(f"| robots | sim s | median wall s | median CPU s | robot-ticks per CPU s | real-time factor (CPU) | per-robot cost vs {base} |")
    print("|---|---|---|---|---|---|---|")
    for n in sizes:
        w, c = statistics.median(walls[n]), statistics.median(cpus[n])
        ticks = fleet(n, args.duration_s).ticks
        print(f"| {n} | {args.duration_s:g} | {w:.2f} | {c:.2f} | {n * ticks / c:,.0f} | {args.duration_s / c:.2f} | {c / n / base_cost:.2f} |")
    print(f"\n{args.repeats} interleaved repeats; python benchmarks/bench_inproc.py --repeats {args.repeats} --duration-s {args.duration_s:g}")


if __name__ == "__main__":
    main()
