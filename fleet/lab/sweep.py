"""Sweeps: the product of parameter lists times seeds, run in parallel lockstep runs (in
process, or over Zenoh one process per node), written to ``results.csv`` and ``results.json`` and summarised as a grouped table.

A parameter is a scenario key ``table.key`` (``radio.loss``, ``inner.kind``,
``inner.l1_v.m``) with a list of values; every combination is a *point*, every point runs
once per seed. A sweep directory is resumable: each finished run is appended to
``runs.jsonl`` at once, and a sweep started again on the same directory runs only the
(point, seed) pairs not in it. Runs are lockstep and seeded, so a point's numbers are the
same as a single run of the same scenario, overrides and seed (``fleet run --transport
inproc``), whatever the number of jobs.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fleet import scenario as sc
from fleet.analysis import summary as report
from fleet.recording import node as recorder_node
from fleet.runtime import die_with_parent, inproc, launcher
from fleet.runtime.host import EXIT_STOPPED as EXIT_TERMINATED
from fleet.runtime.rundir import make_dir, new_run_dir

RUNS_FILE = "runs.jsonl"
WORKER_EXIT_S = 30.0  # a stopped sweep: how long a worker (a Zenoh run's launcher stopping its nodes) may take to exit
# keys of a run's summary that describe the machine, not the science: left out of the
# table and of the comparison of a resumed sweep
MACHINE_KEYS = ("wall_s", "real_time_factor")
TABLE_METRICS = (
    "collisions_robot_robot",
    "collisions_robot_target",
    "min_robot_distance_m",
    "min_simulator_distance_m",
    "max_tracking_error_m",
    "rms_tracking_error_m",
    "final_components",
    "final_speed_mismatch_mps",
)
WORST = {
    "min_robot_distance_m": min,
    "min_simulator_distance_m": min,
    "min_target_distance_m": min,
    "min_relative_connectivity": min,
    "final_relative_connectivity": min,
}  # else max is worst


class SweepError(ValueError):
    """A sweep that cannot run as asked (one-line message)."""


@dataclass(frozen=True)
class Param:
    """One swept scenario key and its values."""

    path: tuple[str, ...]
    values: tuple[Any, ...]

    @property
    def name(self) -> str:
        return ".".join(self.path)


def parse_value(text: str) -> Any:
    """``true``/``false``, an integer, a number, or else the text itself."""
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text.strip()


def parse_set(text: str) -> Param:
    """``table.key=v1,v2,...`` (a key path of at least two parts)."""
    key, sep, vals = text.partition("=")
    path = tuple(p for p in key.strip().split(".") if p)
    if not sep or len(path) < 2 or not vals.strip():
        raise SweepError(f"bad --set '{text}' (use e.g. radio.loss=0,0.1,0.3)")
    return Param(path, tuple(parse_value(v) for v in vals.split(",")))


def overrides(params: Sequence[Param], values: Sequence[Any]) -> dict[str, Any]:
    """The nested override dict of one point (``Scenario.replace`` form)."""
    out: dict[str, Any] = {}
    for p, v in zip(params, values):
        node = out
        for part in p.path[:-1]:
            node = node.setdefault(part, {})
        node[p.path[-1]] = v
    return out


def points(params: Sequence[Param]) -> list[tuple[Any, ...]]:
    return list(itertools.product(*(p.values for p in params)))


def check(ref: str, params: Sequence[Param]) -> sc.Scenario:
    """Load the scenario and every point once (a bad key or value fails before any run)."""
    s = sc.load(ref)
    for values in points(params):
        try:
            s.replace(**overrides(params, values))
        except sc.ScenarioError as exc:
            shown = ", ".join(f"{p.name}={v}" for p, v in zip(params, values))
            raise SweepError(f"point {shown}: {exc}") from None
    return s


def run_one(ref: str, over: dict[str, Any], seed: int, transport: str = "inproc", run_dir: Path | None = None) -> dict[str, Any]:
    """One lockstep run: its summary (the keys ``fleet run`` prints). ``transport="zenoh"``:
    one process per node, as ``python launch.py`` (its run directory ``run_dir``)."""
    s = sc.load(ref)
    s = s.replace(**over) if over else s
    if transport == "zenoh":
        return run_zenoh(s.replace(run={"seed": seed}), run_dir)
    rec, wall = inproc.run(s, seed)
    return report.summary(rec, transport="inproc", clock="lockstep", seed=seed, wall_s=wall)


def run_zenoh(s: sc.Scenario, run_dir: Path | None, record: bool = False) -> dict[str, Any]:
    """``s`` over Zenoh in lockstep, one process per node (the recorder too with ``record``),
    its run directory created at ``run_dir`` (default ``runs/...``); the run's summary."""
    run_dir = new_run_dir(s.name, run_dir)
    args = argparse.Namespace(
        clock="lockstep", rate=1.0, no_record=not record, out=run_dir, listen=[], robot_ids=None, wait_s=None,
        viewer=False, rerun_url=None, summary_json=None, transport="zenoh",
    )  # fmt: skip
    launcher.main(s, args, extra_kinds=(recorder_node.KIND,) if record else ())
    summ = json.loads((run_dir / "summary.json").read_text())
    summ["run_dir"] = str(run_dir)
    return summ


def _key(values: Sequence[Any], seed: int) -> str:
    return json.dumps([list(values), seed])


def _done(out: Path) -> dict[str, dict[str, Any]]:
    """The runs already in a sweep directory, by key."""
    path = out / RUNS_FILE
    got: dict[str, dict[str, Any]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
                got[row["key"]] = row["summary"]
            except (ValueError, KeyError, TypeError):
                continue  # a line cut by an interruption
    return got


Job = tuple[str, dict[str, Any], int]  # (key, overrides, seed)


def run_all(
    ref: str,
    jobs_list: Sequence[Job],
    out: Path,
    jobs: int = 1,
    progress: Callable[[int, int, float], None] | None = None,
    transport: str = "inproc",
) -> dict[str, dict[str, Any]]:
    """Run every job whose key is not yet in ``out``'s runs file, ``jobs`` at a time; return
    every job's summary by key. Each finished run is appended to the runs file at once."""
    make_dir(out, "output directory")
    done = _done(out)
    todo = [j for j in jobs_list if j[0] not in done]
    total, t0 = len(jobs_list), time.monotonic()
    n_done = total - len(todo)
    first = n_done

    def finished(key: str, summ: dict[str, Any]) -> None:
        nonlocal n_done
        with open(out / RUNS_FILE, "a") as f:
            f.write(json.dumps({"key": key, "summary": summ}, default=_json_default) + "\n")
        done[key] = summ
        n_done += 1
        if progress is not None:
            ran = n_done - first
            progress(n_done, total, (time.monotonic() - t0) / ran * (total - n_done))

    if progress is not None:
        progress(n_done, total, math.nan)
    if jobs <= 1 or len(todo) <= 1:
        for key, over, seed in todo:
            finished(key, run_one(ref, over, seed, transport, _run_dir(out, key, transport)))
    else:
        ctx = multiprocessing.get_context("spawn")  # a fresh interpreter per worker: nothing forked mid-state
        pool = ProcessPoolExecutor(
            max_workers=min(jobs, len(todo)), mp_context=ctx, initializer=die_with_parent, initargs=(os.getpid(),)
        )
        old_term = signal.signal(signal.SIGTERM, _terminated)
        try:
            pending = {
                pool.submit(run_one, ref, over, seed, transport, _run_dir(out, key, transport)): key for key, over, seed in todo
            }
            while pending:
                ready, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in ready:
                    finished(pending.pop(fut), fut.result())
        except BaseException as exc:  # Ctrl-C, SIGTERM, a failed run: the runs in flight are stopped, not awaited
            _stop_workers(pool)
            if isinstance(exc, _Terminated):
                raise SystemExit(EXIT_TERMINATED) from None
            raise
        else:
            pool.shutdown()
        finally:
            signal.signal(signal.SIGTERM, old_term)
    return {key: done[key] for key, _, _ in jobs_list}


class _Terminated(KeyboardInterrupt):
    """SIGTERM while a sweep's workers run: unwound like Ctrl-C, exit code 143."""


def _terminated(signum: int, frame: Any) -> None:
    raise _Terminated


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and SIGTERM the workers (a Zenoh run's launcher stops its
    nodes on it); what they finished is in ``runs.jsonl`` already, a resumed sweep runs the rest."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # CPython's pool keeps them here
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(WORKER_EXIT_S)
        if p.is_alive():
            p.kill()
            p.join()


def _run_dir(out: Path, key: str, transport: str) -> Path | None:
    """A Zenoh run's own directory inside the sweep's (its logs, nodes.json)."""
    return out / "runs" / hashlib.sha1(key.encode()).hexdigest()[:12] if transport == "zenoh" else None


def sweep(
    ref: str,
    params: Sequence[Param],
    seeds: Sequence[int],
    out: Path,
    jobs: int = 1,
    progress: Callable[[int, int, float], None] | None = None,
    transport: str = "inproc",
) -> list[dict[str, Any]]:
    """Run every (point, seed) not yet in ``out``; return one row per (point, seed), in grid
    order: ``{"params": {name: value}, "summary": {...}}``. ``progress(done, total, eta_s)``
    is called as runs finish."""
    check(ref, params)
    make_dir(out, "output directory")
    (out / "sweep.json").write_text(
        json.dumps({"scenario": ref, "params": {p.name: list(p.values) for p in params}, "seeds": list(seeds)}, indent=1) + "\n"
    )
    grid = [(values, seed) for values in points(params) for seed in seeds]
    got = run_all(ref, [(_key(v, sd), overrides(params, v), sd) for v, sd in grid], out, jobs, progress, transport)
    rows = [{"params": {p.name: val for p, val in zip(params, v)}, "summary": got[_key(v, sd)]} for v, sd in grid]
    write_results(out, rows)
    return rows


def _json_default(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else str(v)


def _clean(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def write_results(out: Path, rows: Sequence[dict[str, Any]]) -> None:
    """``results.json`` (the rows) and ``results.csv`` (every parameter, then every summary key)."""
    (out / "results.json").write_text(
        json.dumps(
            [{"params": r["params"], "summary": {k: _clean(v) for k, v in r["summary"].items()}} for r in rows],
            indent=1,
            default=_json_default,
        )
        + "\n"
    )
    pnames = list(rows[0]["params"]) if rows else []
    skeys: list[str] = []
    for r in rows:
        skeys += [k for k in r["summary"] if k not in skeys]
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(pnames + skeys)
        for r in rows:
            w.writerow([r["params"][n] for n in pnames] + [_clean(r["summary"].get(k)) for k in skeys])


def grouped(rows: Iterable[dict[str, Any]], metrics: Sequence[str] = TABLE_METRICS) -> list[dict[str, Any]]:
    """One row per point: its parameters, the seeds, and each metric's mean and worst over them."""
    groups: dict[str, list[dict[str, Any]]] = {}
    order: list[str] = []
    for r in rows:
        k = json.dumps(r["params"], sort_keys=True, default=str)
        if k not in groups:
            groups[k] = []
            order.append(k)
        groups[k].append(r)
    out = []
    for k in order:
        rs = groups[k]
        row: dict[str, Any] = dict(rs[0]["params"])
        row["seeds"] = len(rs)
        for name in metrics:
            vals = [r["summary"].get(name) for r in rs]
            vals = [v for v in vals if isinstance(v, (int, float)) and not (isinstance(v, float) and math.isnan(v))]
            row[f"{name} mean"] = sum(vals) / len(vals) if vals else math.nan
            row[f"{name} worst"] = WORST.get(name, max)(vals) if vals else math.nan
        out.append(row)
    return out


def markdown(table: Sequence[dict[str, Any]]) -> str:
    """A grouped table as Markdown (numbers to 4 significant digits)."""
    if not table:
        return ""
    cols = list(table[0])
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r[c]) for c in cols) + " |" for r in table]
    return "\n".join(lines)
