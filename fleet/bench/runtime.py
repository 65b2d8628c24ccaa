"""``fleet bench scale`` (alias ``runtime``): the multi-process runtime over Zenoh at several
fleet sizes: real-time factor, deadline misses, per-process CPU and memory, launch time.

Each size runs ``fleet run`` as a subprocess (one OS process per robot, plus target,
positioning and the launcher, which is also the Zenoh router on ``tcp/127.0.0.1``) on
ch4-flock-30 with the robot count changed and the start box scaled to keep the density, at
the scenario's rates (20 Hz control ticks, 10 Hz radio), without the recorder (``--record``:
with it). Columns:

* real-time factor: sim seconds per wall second, from the first tick to the last
  (lockstep: as fast as the CPUs allow; realtime: 1.00 when every tick keeps its deadline);
* deadline misses: realtime ticks that ended after the next tick was due (all processes);
* service ticks late, truth lag, camera fix age: whether the services and the fabric kept up
  (the summary's overload verdict);
* ticks on dead reckoning, robot-robot contacts: whether the run was still the scenario
  (an overloaded realtime run's stale fixes make the flock drift and collide: a long run
  shows it where 20 s do not, README "Long runs in real time");
* launch to first tick: from the launcher's start (after the command line has loaded the
  scenario) to tick 0, i.e. forking every node, connecting, subscribing;
* per robot process: CPU seconds per sim second (1.0 = one core busy), the share of its
  wall time inside ``tick()``, peak RSS and PSS (shared pages split among the processes);
* launcher: CPU per sim second from tick 0 on (the router's threads included);
* load avg: the machine's 1-minute load average at the end of the run (this run's own
  processes included; anything well above the process count means other work competed).

``check_equivalence`` also runs the acceptance size (10 robots, 20 s, 20 % loss, 50 ms
latency) and compares its trajectory hash with ``--transport inproc``.

Every process a run starts is gone when :func:`launch` returns: on an error or an interrupt
the launcher is asked to stop (SIGTERM; it stops its node processes), then killed; node
processes still alive after it (they get SIGTERM when the launcher dies) are killed by PID,
and counted in the report's ``stray_processes``.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fleet.bench import footer, say, sizes_text, threads
from fleet.nodes import onboard as onboard_loop
from fleet.runtime import RunError, host
from fleet.runtime.children import sigterm_raises
from fleet.wire import fast

BASE_SCENARIO = "ch4-flock-30"
BASE_HALF_M = 20.0  # the start box's half side at 30 robots, scaled with sqrt(n / 30)
LAUNCHER_STOP_S = 30.0  # after SIGTERM, how long the launcher may take to stop its nodes and exit
NODE_EXIT_S = 10.0  # after the launcher exited, how long its node processes may take to follow
EQUIVALENCE = {"robots": 10, "duration_s": 20.0, "loss": 0.2, "latency_ms": 50.0}
# the summary fields the table uses, kept in the report as they were measured
FIELDS = (
    "duration_s",
    "wall_s",
    "ticks_completed",
    "processes",
    "real_time_factor",
    "deadline_misses",
    "deadline_miss_rate",
    "max_lateness_ms",
    "time_to_first_tick_s",
    "cpu_s_robot_mean",
    "compute_s_robot_mean",
    "rss_mb_robot_mean",
    "pss_mb_robot_mean",
    "cpu_s_launcher_run",
    "robots_crashed",
    "trajectory_sha256",
    # realtime: whether the machine kept up (the summary's overload verdict and its numbers)
    "service_deadline_miss_rate",
    "truth_lag_max_s",
    "fix_age_mean_s",
    "overload",
    # whether the run was still the scenario: the robots on their cameras, the flock apart
    "dead_reckoning_fraction",
    "collisions_robot_robot",
)


def scenario_file(tmp: Path, n: int) -> Path:
    """A scenario file: ch4-flock-30 with ``n`` robots, its start box scaled to keep the density."""
    half = BASE_HALF_M * math.sqrt(n / 30.0)
    path = tmp / f"bench-{n}.toml"
    path.write_text(
        f'extends = "{BASE_SCENARIO}"\n[run]\nname = "bench-{n}"\nrobots = {n}\n'
        f"[arena]\ninit_x_m = [{-half}, {half}]\ninit_y_m = [{-half}, {half}]\n"
    )
    return path


def node_env() -> dict[str, str]:
    """This environment, with this ``fleet`` package first on the path of the subprocess."""
    root = str(Path(__file__).resolve().parents[2])
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": root + (os.pathsep + path if path else "")}


def _ours(pid: int, run_dir: Path) -> bool:
    """The process is alive (not a zombie) and one of this run's (its command line names the run directory)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                return False
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return str(run_dir).encode() in f.read()
    except (OSError, IndexError):
        return False


def reap_nodes(run_dir: Path) -> int:
    """Kill the run's node processes still alive ``NODE_EXIT_S`` after the launcher; how many there were."""
    try:
        pids = [int(p) for p in json.loads((run_dir / "run.json").read_text()).get("children", {}).values()]
    except (OSError, ValueError):
        return 0  # the launcher never started a node
    deadline = time.monotonic() + NODE_EXIT_S
    while (alive := [p for p in pids if _ours(p, run_dir)]) and time.monotonic() < deadline:
        time.sleep(0.05)
    for p in alive:
        try:
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass
    return len(alive)


def stop_launcher(proc: subprocess.Popen[str]) -> None:
    """Ask the launcher to stop (it stops its nodes), then kill it."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.communicate(timeout=LAUNCHER_STOP_S)
        except subprocess.TimeoutExpired:
            proc.kill()
    proc.communicate()


def run_launcher(
    cmd: list[str],
    cwd: Path,
    run_dir: Path,
    while_running: Callable[[subprocess.Popen[str]], None] | None = None,
    env: dict[str, str] | None = None,
) -> tuple[subprocess.Popen[str], str, int]:
    """Run a launcher command to its end (``while_running(proc)`` meanwhile, if given); its
    process, its stderr, and how many node processes outlived it and had to be killed. A
    signal or an error on the way stops the launcher and its nodes first."""
    with sigterm_raises():
        proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=cwd,
            env={**node_env(), **(env or {})},
        )
        try:
            if while_running is not None:
                while_running(proc)
            _, err = proc.communicate()
        except BaseException:
            stop_launcher(proc)
            raise
        finally:
            strays = reap_nodes(run_dir)
    return proc, err, strays


def launch(tmp: Path, args: list[str], env: dict[str, str] | None = None, record: bool = False) -> dict[str, Any]:
    """``fleet run ARGS --no-record`` in ``tmp`` (``record``: with the recorder, its ``.rrd``
    deleted after; ``env``: extra environment variables); its summary, plus
    ``stray_processes`` (node processes that outlived the launcher and had to be killed) and
    ``cpu_parts`` (:func:`fleet.bench.threads.parts`: CPU by process role and thread kind).
    Raises :class:`RunError` if the run fails."""
    stamp = time.monotonic_ns()
    out, run_dir = tmp / f"summary-{stamp}.json", tmp / f"run-{stamp}"
    rec = [] if record else ["--no-record"]
    cmd = [sys.executable, "-m", "fleet.cli", "run", *args, *rec, "--summary-json", str(out), "--out", str(run_dir)]
    samplers: list[threads.Sampler] = []
    t_start = time.monotonic()
    try:
        proc, err, strays = run_launcher(
            cmd, tmp, run_dir, env=env, while_running=lambda p: samplers.append(threads.Sampler(p.pid))
        )
    finally:
        for sm in samplers:
            sm.stop()
    if proc.returncode != 0:
        raise RunError(f"launcher failed ({proc.returncode}): {err[-2000:]}")
    summ = json.loads(out.read_text())
    summ["stray_processes"] = strays
    ttft = summ.get("time_to_first_tick_s")  # not for an in-process run
    ok = samplers and ttft is not None and math.isfinite(ttft)
    summ["cpu_parts"] = threads.parts(samplers[0].samples, t_start + ttft, summ["wall_s"], summ["real_time_factor"]) if ok else {}
    if summ["cpu_parts"]:  # what measuring cost, per sim second of the whole run
        summ["cpu_parts"]["sampler"] = samplers[0].cpu_s / summ["duration_s"]
    for rrd in run_dir.glob("*.rrd"):
        rrd.unlink()
    return summ


def main(
    sizes: list[int],
    clocks: list[str],
    duration_s: float = 20.0,
    check_equivalence: bool = False,
    repeats: int = 1,
    onboard: tuple[str, ...] = ("auto",),
    record: bool = False,
    wire: tuple[str, ...] = ("auto",),
    services_nice: tuple[str, ...] = ("0",),
) -> dict[str, Any]:
    """Run every clock at every size with every onboard loop (``FLEET_ONBOARD``: ``auto``,
    ``c``, ``python``), every wire path (``FLEET_WIRE``, the same choices) and every niceness
    of the services (``FLEET_SERVICES_NICE``), ``repeats`` times each, interleaved (after the
    equivalence check if asked for); the report. A row is the run of median real-time factor
    among its repeats (a measured run, every number of it), with the repeats' range beside it;
    with two variants (two onboard loops, two wire paths or two niceness values),
    ``onboard_ratios`` holds each clock and size's ratios between them. ``record``: the
    recorder on (the Rerun recording is written and then deleted)."""
    variants = [(o, w, v) for o in onboard for w in wire for v in services_nice]
    rows: list[dict[str, Any]] = []
    equivalence = None
    strays = 0
    with tempfile.TemporaryDirectory(prefix="bench-runtime-") as d:
        tmp = Path(d)
        if check_equivalence:
            e = EQUIVALENCE
            common = [
                BASE_SCENARIO,
                "--robots",
                str(e["robots"]),
                "--duration-s",
                f"{e['duration_s']:g}",
                "--loss",
                f"{e['loss']:g}",
                "--latency-ms",
                f"{e['latency_ms']:g}",
            ]
            z = launch(tmp, common)
            i = launch(tmp, common + ["--transport", "inproc"])
            strays += z["stray_processes"] + i["stray_processes"]
            equivalence = {
                **e,
                "zenoh_sha256": z["trajectory_sha256"],
                "inproc_sha256": i["trajectory_sha256"],
                "identical": z["trajectory_sha256"] == i["trajectory_sha256"],
            }
        runs: dict[tuple[str, int, str, str], list[dict[str, Any]]] = {}
        for rep in range(repeats):
            for clock in clocks:
                for n in sizes:
                    for o, w, v in variants:
                        args = [str(scenario_file(tmp, n)), "--duration-s", str(duration_s), "--clock", clock]
                        env = {onboard_loop.ENV: o, fast.ENV: w, host.SERVICES_NICE_ENV: v}
                        summ = launch(tmp, args, env=env, record=record)
                        strays += summ["stray_processes"]
                        r = row(clock, n, summ, os.getloadavg()[0], o, w, v)
                        r["cut_short"] = summ["duration_s"] < duration_s - 1e-9  # the summary's span, shortened
                        runs.setdefault((clock, n, o, w, v), []).append(r)
                        say(f"  {clock} {n} {variant(o, w, v)} (run {rep + 1}/{repeats}): RTF {summ['real_time_factor']:.2f}")
        rows = [_median_row(r) for r in runs.values()]
    command = f"fleet bench scale --sizes {sizes_text(sizes)} --clocks {','.join(clocks)} --duration-s {duration_s:g}"
    command += (
        (f" --repeats {repeats}" if repeats > 1 else "")
        + (f" --onboard {','.join(onboard)}" if onboard != ("auto",) else "")
        + (f" --wire {','.join(wire)}" if wire != ("auto",) else "")
        + (f" --services-nice {','.join(services_nice)}" if services_nice != ("0",) else "")
    )
    command += " --record" if record else ""
    return {
        "benchmark": "scale",
        "command": command + (" --check-equivalence" if check_equivalence else ""),
        "cpus": os.cpu_count(),
        "params": {
            "sizes": sizes,
            "clocks": clocks,
            "duration_s": duration_s,
            "check_equivalence": check_equivalence,
            "repeats": repeats,
            "onboard": list(onboard),
            "wire": list(wire),
            "services_nice": list(services_nice),
            "record": record,
        },
        "equivalence": equivalence,
        "rows": rows,
        "onboard_ratios": _ratios(rows, [variant(o, w, v) for o, w, v in variants]),
        "stray_processes": strays,
    }


def _median_row(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The run of median real-time factor (the lower middle one of an even count) among the
    repeats that kept all their data (all of them if none did), with the range of the repeats'
    real-time factors and robot CPU, how many were cut short, and every repeat's row. A run
    cut short (some robots' reports lost: its summary covers the ticks every robot reported)
    says nothing about the fleet's speed: its RTF is the shortened span's."""
    whole = [r for r in rows if not r.get("cut_short")] or rows
    ranked = sorted(whole, key=lambda r: r["real_time_factor"])
    med = dict(ranked[(len(ranked) - 1) // 2])
    med["cut_short_runs"] = sum(1 for r in rows if r.get("cut_short"))
    for key in ("real_time_factor", "robot_cpu_per_sim_s"):
        vals = [r[key] for r in rows]
        med[key + "_range"] = [min(vals), max(vals)]
    med["repeats"] = rows
    return med


def variant(onboard: str, wire: str, services_nice: str = "0") -> str:
    """A row's onboard loop, wire path and services' niceness, as the ratios name them."""
    return f"onboard {onboard}, wire {wire}" + (f", services nice {services_nice}" if services_nice != "0" else "")


def _ratios(rows: list[dict[str, Any]], variants: list[str]) -> list[dict[str, Any]]:
    """With two variants (:func:`variant`): per clock and size, the first's RTF over the
    second's and the second's robot CPU over the first's (both > 1 when the first is the faster)."""
    if len(variants) != 2:
        return []
    a, b = variants
    by = {(r["clock"], r["robots"], variant(r["onboard"], r.get("wire", "auto"), r.get("services_nice", "0"))): r for r in rows}
    out = []
    for clock, n, choice in by:
        if choice == a and (clock, n, b) in by:
            x, y = by[(clock, n, a)], by[(clock, n, b)]
            out.append(
                {
                    "clock": clock,
                    "robots": n,
                    "rtf_ratio": x["real_time_factor"] / y["real_time_factor"],
                    "robot_cpu_ratio": y["robot_cpu_per_sim_s"] / x["robot_cpu_per_sim_s"],
                }
            )
    return out


def row(
    clock: str, n: int, x: dict[str, Any], load_1min: float, onboard: str = "auto", wire: str = "auto", services_nice: str = "0"
) -> dict[str, Any]:
    """One table row: the summary's fields and what the table derives from them."""
    sim, wall = x["duration_s"], x["wall_s"]
    return {
        "clock": clock,
        "robots": n,
        "onboard": onboard,
        "wire": wire,
        "services_nice": services_nice,
        **{k: x.get(k) for k in FIELDS},
        "processes_total": x["processes"] + 1,  # the launcher too
        "robot_cpu_per_sim_s": x["cpu_s_robot_mean"] / sim,
        "robot_busy_share": x["compute_s_robot_mean"] / wall if wall > 0 else math.nan,
        "launcher_cpu_per_sim_s": x["cpu_s_launcher_run"] / sim,
        "load_1min": load_1min,
        "cpu_parts": x.get("cpu_parts", {}),
    }


def _f(v: Any, fmt: str) -> str:
    return "nan" if v is None else format(v, fmt)


def _pct(v: Any) -> str:
    return "nan" if v is None else f"{100 * v:.0f} %"


def render(report: dict[str, Any]) -> str:
    out = []
    e = report["equivalence"]
    if e is not None:
        out.append(
            f"equivalence ({e['robots']} robots, {e['duration_s']:g} s, loss {e['loss']:g}, latency {e['latency_ms']:g} ms): "
            f"zenoh {e['zenoh_sha256'][:16]} inproc {e['inproc_sha256'][:16]} -> {'identical' if e['identical'] else 'DIFFERENT'}\n"
        )
    header = (
        "| clock | robots | onboard | wire | services nice | processes | real-time factor (range) | deadline misses | max lateness ms "
        "| service ticks late | truth lag s | camera fix age s | ticks on dead reckoning | robot-robot contacts | launch to first tick s "
        "| robot CPU s/sim s (range) | robot in tick() | robot RSS MB | robot PSS MB | launcher CPU s/sim s | crashed | load avg |"
    )
    out += [header, "|---" * (header.count("|") - 1) + "|"]
    span = lambda x, k, f: "" if len(x.get("repeats", ())) < 2 else f" ({x[k + '_range'][0]:{f}}-{x[k + '_range'][1]:{f}})"  # noqa: E731
    cut = lambda x: f", {x['cut_short_runs']} cut short" if x.get("cut_short_runs") else ""  # noqa: E731
    for x in report["rows"]:
        rt = x["clock"] == "realtime"
        miss = f"{x['deadline_misses']} ({100 * x['deadline_miss_rate']:.1f} %)" if rt else "-"
        late = f"{x['max_lateness_ms']:.0f}" if rt else "-"
        svc = f"{100 * x['service_deadline_miss_rate']:.0f} %" if rt and x.get("service_deadline_miss_rate") is not None else "-"
        lag = _f(x.get("truth_lag_max_s"), ".2f") if rt else "-"
        busy = "nan" if x["robot_busy_share"] is None else f"{100 * x['robot_busy_share']:.0f}"
        out.append(
            f"| {x['clock']} | {x['robots']} | {x['onboard']} | {x.get('wire', 'auto')} | {x.get('services_nice', '0')} | {x['processes_total']} "
            f"| {_f(x['real_time_factor'], '.2f')}{span(x, 'real_time_factor', '.2f')}{cut(x)} | {miss} | {late} "
            f"| {svc} | {lag} | {_f(x.get('fix_age_mean_s'), '.2f')} | {_pct(x.get('dead_reckoning_fraction'))} "
            f"| {_f(x.get('collisions_robot_robot'), '.0f')} "
            f"| {_f(x['time_to_first_tick_s'], '.2f')} | {_f(x['robot_cpu_per_sim_s'], '.3f')}{span(x, 'robot_cpu_per_sim_s', '.3f')} "
            f"| {busy} % "
            f"| {_f(x['rss_mb_robot_mean'], '.0f')} | {_f(x['pss_mb_robot_mean'], '.1f')} | {_f(x['launcher_cpu_per_sim_s'], '.2f')} "
            f"| {x['robots_crashed']} | {x['load_1min']:.1f} |"
        )
    if report.get("onboard_ratios"):
        p = report["params"]
        a, b = [variant(o, w, v) for o in p["onboard"] for w in p.get("wire", ["auto"]) for v in p.get("services_nice", ["0"])]
        out.append(f"\n| clock | robots | RTF {a} / {b} | robot CPU {b} / {a} |\n|---|---|---|---|")
        for r in report["onboard_ratios"]:
            out.append(f"| {r['clock']} | {r['robots']} | {r['rtf_ratio']:.2f} | {r['robot_cpu_ratio']:.2f} |")
    out.append(render_parts(report["rows"]))
    out.append("\n" + footer(report))
    return "\n".join(out)


PARTS = (  # (column, part of fleet.bench.threads.parts)
    ("robot: Python", "robot python"),
    ("robot: Zenoh", "robot zenoh"),
    ("launcher: Python (collector, clock)", "launcher python"),
    ("launcher: Zenoh (router)", "launcher zenoh"),
    ("positioning", "positioning"),
    ("target", "target"),
    ("recorder", "recorder"),
)


def render_parts(rows: list[dict[str, Any]]) -> str:
    """The table of CPU by part (the steady window of each row's run)."""
    out = [
        "\nCPU by part, CPU s per sim s over each run's steady part (robots: per robot; the rest: per process; "
        "all: every process, in cores at real time)",
        "| clock | robots | " + " | ".join(c for c, _ in PARTS) + " | all | the sampler itself |",
        "|---|---|" + "---|" * (len(PARTS) + 2),
    ]
    for x in rows:
        p = x.get("cpu_parts") or {}
        if not p:
            continue
        cells = []
        for _, part in PARTS:
            keys_ = [k for k in p if k == part or k.startswith(part + " ")]
            cells.append(f"{sum(p[k] for k in keys_):.4f}" if keys_ else "-")
        out.append(
            f"| {x['clock']} | {x['robots']} | " + " | ".join(cells) + f" | {p['total']:.2f} | {p.get('sampler', math.nan):.3f} |"
        )
    return "\n".join(out)
