"""Cost of the Rerun recorder per tick, and its memory over a long run.

The fleet is run in process once per size (10 Hz ticks: ``tick_s = 0.1``, 20 onboard
substeps, so the control loops keep their step) and every tick's messages are kept; then a
:class:`fleet.recorder.RerunSink` writing an ``.rrd`` replays them, timed per
``observe`` call. For memory the recorded ticks are replayed over and over (``--memory-ticks``
ticks in all) while the process's resident set is sampled; growth is measured from a third of
the way in (after the allocators' warm-up) to the end.

    python benchmarks/bench_recorder.py [--robots 10,30,100] [--duration-s 20] [--memory-ticks 6000]

Prints a markdown table. "CPU/tick" is the process CPU time (the calling thread plus the
SDK's batcher and writer threads) divided by the ticks; "budget" is the share of a 100 ms
tick of wall time the recorder takes.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fleet import inproc, recorder  # noqa: E402
from fleet import scenario as sc  # noqa: E402


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def bench(n: int, duration_s: float, memory_ticks: int, tmp: Path) -> dict[str, float]:
    s = sc.load("ch4-flock-30").replace(run={"robots": n, "duration_s": duration_s, "tick_s": 0.1, "substeps": 20})
    ticks: list[list] = []
    inproc.run(s, s.run.seed, on_tick=lambda k, msgs: ticks.append(list(msgs)))
    path = tmp / f"bench-{n}.rrd"
    sink = recorder.RerunSink(s, rrd_path=path)
    per = []
    c0, w0 = time.process_time(), time.perf_counter()
    for k, msgs in enumerate(ticks):
        a = time.perf_counter()
        sink.observe(k, msgs)
        per.append(time.perf_counter() - a)
    cpu = time.process_time() - c0
    wall = time.perf_counter() - w0
    # memory: keep replaying the same ticks on an ever-later timeline
    samples = []
    k = len(ticks)
    warm = None
    while k < memory_ticks:
        sink.observe(k, ticks[k % len(ticks)])
        k += 1
        if k % 250 == 0:
            samples.append((k, rss_mb()))
            if warm is None and k >= memory_ticks // 3:
                warm = samples[-1]
    sink.close()
    size = path.stat().st_size
    end = samples[-1] if samples else (k, rss_mb())
    warm = warm or end
    growth = (end[1] - warm[1]) / max(1, end[0] - warm[0]) * 1000.0
    per_ms = np.array(per) * 1e3
    return {
        "robots": n,
        "ticks": len(ticks),
        "wall_ms": wall / len(ticks) * 1e3,
        "p50_ms": float(np.percentile(per_ms, 50)),
        "p99_ms": float(np.percentile(per_ms, 99)),
        "cpu_ms": cpu / len(ticks) * 1e3,
        "rss_warm_mb": warm[1],
        "rss_end_mb": end[1],
        "growth_mb_per_1000": growth,
        "mem_ticks": end[0],
        "kb_per_tick": size / 1024.0 / max(1, k),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", default="10,30,100")
    p.add_argument("--duration-s", type=float, default=20.0)
    p.add_argument("--memory-ticks", type=int, default=6000)
    a = p.parse_args()
    sizes = [int(x) for x in a.robots.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            rows.append(bench(n, a.duration_s, a.memory_ticks, Path(tmp)))
            print(f"# {n} robots done", file=sys.stderr)
    print(f"`python benchmarks/bench_recorder.py --robots {a.robots} --duration-s {a.duration_s:g} --memory-ticks {a.memory_ticks}`"
          f" (10 Hz ticks; peak RSS of the whole benchmark {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB)\n")
    print("| robots | wall/tick mean | p50 | p99 | CPU/tick | budget of 100 ms | RSS after warm-up -> end (ticks) | growth per 1000 ticks | file per tick |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['robots']} | {r['wall_ms']:.2f} ms | {r['p50_ms']:.2f} ms | {r['p99_ms']:.2f} ms | {r['cpu_ms']:.2f} ms | "
              f"{r['wall_ms'] / 100 * 100:.1f} % | {r['rss_warm_mb']:.0f} -> {r['rss_end_mb']:.0f} MB ({r['mem_ticks']}) | "
              f"{r['growth_mb_per_1000']:+.2f} MB | {r['kb_per_tick']:.1f} kB |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
