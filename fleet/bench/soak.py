"""Soak: a realtime fleet run for a long time with its radio changed live at intervals, and
every process's memory and every file of the run sampled as it goes: is anything growing,
is anything lost?

``fleet bench soak --robots 10 --duration-s 3600`` runs ``ch4-flock-30`` in realtime (with
its recording) as a subprocess, its target going round and round a closed path (an octagon
of radius :data:`LOOP_RADIUS_M`, as a testbed's target would, instead of driving off in a
straight line: the Zenoh router keeps a few kilobytes for every key expression it has ever
seen, and a fleet that keeps entering new spatial cells keeps making new keys), changes the radio every ``--impair-every-s``
(``fleet impair``: loss and latency alternate between two settings), samples each process's
RSS and PSS and the size of each file of the run directory every ``--sample-every-s``, and
reports per process the memory after the warm-up, at the end and its growth per hour (a
least-squares slope over the samples after the warm-up), the files' growth, and what the
summary says was lost (ticks completed against the run's, dropped samples, live changes
applied against those sent).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from fleet.bench import say
from fleet.bench.runtime import run_launcher
from fleet.runtime import RunError, control
from fleet.wire import messages as m

WARMUP_FRACTION = 0.2  # samples in the first fifth of the run are start-up, not growth
IMPAIRMENTS = ((0.1, 20.0), (0.3, 100.0))  # (loss, latency ms) alternated by the live changes
KIB_PER_MB = 1024.0
LOOP_RADIUS_M = 40.0  # the target's octagon: 45 deg turns (Fig 4.8's), 245 m a lap, ~4 min at 1 m/s


def loop_scenario(duration_s: float) -> str:
    """``ch4-flock-30`` with its target going round the octagon for ``duration_s`` (TOML)."""
    r = LOOP_RADIUS_M  # centred at (-r, 0): the first corner is the scenario's start, the origin
    corners = [(r * math.cos(math.pi / 4 * j) - r, r * math.sin(math.pi / 4 * j)) for j in range(8)]
    side = math.dist(corners[0], corners[1])
    laps = math.ceil(duration_s * 1.0 / (8 * side)) + 1  # at the scenario's 1 m/s
    points = (corners[1:] + corners[:1]) * laps
    return "\n".join([
        'extends = "ch4-flock-30"', "", "[run]",
        f'description = "soak: ch4-flock-30 with its target round an octagon of radius {LOOP_RADIUS_M:g} m"', "",
        "[target]", f"start_xy_m = [{corners[0][0]!r}, {corners[0][1]!r}]",
        "waypoints_m = [" + ", ".join(f"[{x!r}, {y!r}]" for x, y in points) + "]", "",
    ])  # fmt: skip


def _memory(pid: int) -> tuple[float, float] | None:
    """(RSS, PSS) in MB of a live process, None if it is gone."""
    try:
        rss = next(int(ln.split()[1]) for ln in Path(f"/proc/{pid}/status").read_text().splitlines() if ln.startswith("VmRSS:"))
        pss = next(
            int(ln.split()[1]) for ln in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines() if ln.startswith("Pss:")
        )
        return rss / KIB_PER_MB, pss / KIB_PER_MB
    except (OSError, StopIteration, ValueError, IndexError):
        return None


def _slope_per_hour(t: list[float], v: list[float]) -> float:
    if len(t) < 2:
        return float("nan")
    return float(np.polyfit(np.asarray(t), np.asarray(v), 1)[0]) * 3600.0


def main(
    robots: int = 10, duration_s: float = 3600.0, impair_every_s: float = 60.0, sample_every_s: float = 10.0
) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp(prefix="fleet-soak-"))
    run_dir = tmp / "run"
    summary_path = tmp / "summary.json"
    scenario = tmp / "soak.toml"
    scenario.write_text(loop_scenario(duration_s))
    cmd = [sys.executable, "-m", "fleet.cli", "run", str(scenario), "--robots", str(robots), "--duration-s", str(duration_s),
           "--clock", "realtime", "--out", str(run_dir), "--summary-json", str(summary_path)]  # fmt: skip
    mem: dict[str, list[tuple[float, float, float]]] = {}  # process -> [(t, rss, pss)]
    files: dict[str, list[tuple[float, int]]] = {}
    sent = 0

    def sample(proc: subprocess.Popen[str]) -> None:
        nonlocal sent
        t0, next_sample, next_impair = time.monotonic(), 0.0, impair_every_s
        while proc.poll() is None:
            time.sleep(min(1.0, sample_every_s))
            t = time.monotonic() - t0
            try:
                info = json.loads((run_dir / "run.json").read_text())
            except (OSError, ValueError):
                continue
            if t >= next_sample:
                next_sample += sample_every_s
                pids = {"launcher": proc.pid, **info.get("children", {})}
                for name, pid in pids.items():
                    got = _memory(int(pid))
                    if got is not None:
                        mem.setdefault(name, []).append((t, *got))
                for f in run_dir.iterdir():
                    if f.is_file():
                        files.setdefault(f.name, []).append((t, f.stat().st_size))
            # the last change goes out a period before the run's end, so it lands inside the run
            if t >= next_impair and next_impair + impair_every_s <= duration_s and info.get("router_open"):
                loss, lat = IMPAIRMENTS[sent % len(IMPAIRMENTS)]
                try:
                    control.send(m.Impair(loss=loss, latency_ms=lat), run_dir=run_dir, connect=None, run=None, at_s=None)
                    sent += 1
                except RunError as exc:
                    say(f"soak: an impairment was not sent: {exc}")
                next_impair += impair_every_s

    proc, err, strays = run_launcher(cmd, tmp, run_dir, sample)
    if proc.returncode != 0:
        raise RunError(f"the soak run failed ({proc.returncode}): {err[-2000:]}")
    summ = json.loads(summary_path.read_text())
    procs = {}
    for name, samples in sorted(mem.items()):
        warm = [s for s in samples if s[0] >= WARMUP_FRACTION * samples[-1][0]] or samples
        procs[name] = {"samples": len(samples), "rss_mb_after_warmup": warm[0][1], "rss_mb_end": warm[-1][1],
                       "rss_mb_max": max(s[1] for s in samples), "pss_mb_end": warm[-1][2],
                       "rss_mb_per_hour": _slope_per_hour([s[0] for s in warm], [s[1] for s in warm])}  # fmt: skip
    file_growth = {n: {"bytes_end": s[-1][1], "bytes_per_minute": _slope_per_hour([x[0] for x in s], [x[1] for x in s]) / 60.0}
                   for n, s in sorted(files.items())}  # fmt: skip
    ticks = round(duration_s / 0.05)
    return {
        "benchmark": "soak",
        "command": f"fleet bench soak --robots {robots} --duration-s {duration_s:g} --impair-every-s {impair_every_s:g} "
        f"--sample-every-s {sample_every_s:g}",
        "scenario": f"ch4-flock-30, its target round an octagon of radius {LOOP_RADIUS_M:g} m",
        "robots": robots, "duration_s": duration_s, "impair_every_s": impair_every_s, "sample_every_s": sample_every_s,
        "processes": procs, "files": file_growth, "impairments_sent": sent,
        "live_changes_applied": summ.get("live_changes"), "ticks_completed": summ.get("ticks_completed"), "ticks": ticks,
        "malformed_dropped": summ.get("malformed_dropped"), "deadline_miss_rate": summ.get("deadline_miss_rate"),
        "real_time_factor": summ.get("real_time_factor"), "stray_processes": strays,
        "worst_rss_mb_per_hour": max((p["rss_mb_per_hour"] for p in procs.values()), default=float("nan")),
    }  # fmt: skip


def render(report: dict[str, Any]) -> str:
    rows = [
        "| process | RSS after warm-up (MB) | RSS at the end (MB) | growth (MB/h) | PSS at the end (MB) |",
        "|---|---|---|---|---|",
    ]
    procs = report["processes"]
    robots = [n for n in procs if n.startswith("robot/")]
    show = [n for n in procs if not n.startswith("robot/")] + robots[:1]
    for name in show:
        p = procs[name]
        rows.append(
            f"| {name} | {p['rss_mb_after_warmup']:.1f} | {p['rss_mb_end']:.1f} | {p['rss_mb_per_hour']:+.2f} | {p['pss_mb_end']:.1f} |"
        )
    if len(robots) > 1:
        worst = max(robots, key=lambda n: procs[n]["rss_mb_per_hour"])
        rows.append(f"| worst robot ({worst}) | {procs[worst]['rss_mb_after_warmup']:.1f} | {procs[worst]['rss_mb_end']:.1f} | "
                    f"{procs[worst]['rss_mb_per_hour']:+.2f} | {procs[worst]['pss_mb_end']:.1f} |")  # fmt: skip
    files = report["files"]
    big = sorted(files, key=lambda n: -files[n]["bytes_per_minute"])[:3]
    rows.append("")
    rows.append("files growing fastest: " + ", ".join(f"{n} {files[n]['bytes_per_minute'] / 1024:.1f} KiB/min" for n in big))
    rows.append(f"ticks completed {report['ticks_completed']} of {report['ticks']}; live changes applied "
                f"{report['live_changes_applied']} of {report['impairments_sent']} sent; samples dropped "
                f"{report['malformed_dropped']}; deadline miss rate {report['deadline_miss_rate']}; stray processes "
                f"{report['stray_processes']}")  # fmt: skip
    return "\n".join(rows)
