"""Looking back at a run: ``fleet review`` (its summary, its recording in the viewer),
``fleet metrics`` (every metric recomputed from the recording alone) and ``fleet plot``
(thesis-style figures)."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from fleet.analysis import summary as report
from fleet.cli.args import UsageError, out_dir, out_file, port
from fleet.recording import plots, readback, tools
from fleet.runtime.children import sigterm_raises

WEB_STOP_TIMEOUT_S = 5.0  # the web server may take this long to stop after SIGTERM


def _recording_path(p: Path) -> Path:
    path = p / "recording.rrd" if p.is_dir() else p
    if not path.is_file():
        raise UsageError(f"no recording at {path}")
    return path


def _read(p: Path) -> readback.Recording:
    return readback.read(p)  # a ReadbackError is reported in one line


def _note_incomplete(r: readback.Recording, path: Path) -> None:
    if not r.complete:
        s = r.record.s
        print(
            f"note: {path} is from an interrupted run{'' if r.closed else ' (not closed)'}: recorded up to tick {r.last_tick} of {s.ticks} "
            f"(t = {r.last_tick * s.run.tick_s:g} s){'; its cut tail was repaired' if r.repaired else ''}",
            file=sys.stderr,
        )


def cmd_metrics(args: argparse.Namespace) -> int:
    path = _recording_path(args.recording)
    r = _read(path)
    _note_incomplete(r, path)
    summ = readback.recomputed_summary(r)
    print(report.table(summ))
    if args.summary_json:
        report.write_json(summ, args.summary_json)
    if args.compare:
        try:
            ref = json.loads(Path(args.compare).read_text())
        except (OSError, ValueError) as exc:
            raise UsageError(f"cannot read {args.compare}: {exc}") from None
        bad = readback.compare_metrics(summ, ref)
        if bad:
            print("metrics differ from " + str(args.compare) + ": " + "; ".join(bad), file=sys.stderr)
            return 1
        print(f"metrics match {args.compare}", file=sys.stderr)
    return 0


def cmd_review(args: argparse.Namespace) -> int:
    path = _recording_path(args.run)
    summary_json = path.parent / "summary.json"
    if summary_json.is_file():
        try:
            print(report.table(json.loads(summary_json.read_text())))
        except ValueError:
            raise UsageError(f"{summary_json}: not valid JSON") from None
    else:
        r = _read(path)
        _note_incomplete(r, path)
        print(report.table(readback.recomputed_summary(r)))
    if args.no_viewer:
        return 0
    if args.web:
        return _serve_web(path, args.bind, args.port)
    if not tools.display_available():
        print(f"error: {tools.NO_DISPLAY}; open {path} where there is one (rerun {path})", file=sys.stderr)
        return 1
    tools.disable_analytics()
    cmd = [*tools.rerun_cli(), "--bind", "127.0.0.1", "--port", str(tools.free_port()), str(path)]
    rc = subprocess.call(cmd, env=tools.cli_env(), stdin=subprocess.DEVNULL)
    if rc != 0:
        print(f"error: the Rerun viewer exited with code {rc}", file=sys.stderr)
        return 1
    return 0


def _serve_web(path: Path, bind: str, port: int | None) -> int:
    """Serve the recording to the web viewer until Ctrl-C (or SIGTERM)."""
    proc, url = tools.serve_web(path, bind, port)
    print(f"web viewer: {url}", flush=True)
    print("(Ctrl-C stops it)", file=sys.stderr, flush=True)
    try:
        with sigterm_raises():
            proc.wait()
    except (KeyboardInterrupt, SystemExit):  # Ctrl-C or SIGTERM: a normal end
        pass
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=WEB_STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return 0


def _plot_sweep(args: argparse.Namespace) -> int:
    rows = json.loads((args.run / "results.json").read_text())
    names = list(rows[0]["params"]) if rows else []
    varied = [n for n in names if len({json.dumps(r["params"][n]) for r in rows}) > 1] or names
    x = args.x or (varied[0] if varied else None)
    by = args.by if args.by is not None else next((n for n in varied if n != x), None)
    for name in (x, by):
        if name is not None and name not in names:
            raise UsageError(f"fleet plot: '{name}' is not a parameter of this sweep ({', '.join(names)})")
    if x is None:
        raise UsageError("fleet plot: the sweep has no parameter")
    metric = args.metric or "max_tracking_error_m"
    if rows and metric not in rows[0]["summary"]:
        raise UsageError(f"fleet plot: no summary key '{metric}'")
    out = args.out or (args.run / "plots")
    print(plots.sweep_plot(rows, out / f"{metric}-vs-{x}.png", metric, x, by))
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    if args.run.is_dir() and (args.run / "results.json").is_file():  # a sweep directory
        return _plot_sweep(args)
    path = _recording_path(args.run)
    r = _read(path)
    _note_incomplete(r, path)
    out = args.out or (path.parent / "plots")
    times = None
    if args.times:
        try:
            times = [float(t) for t in args.times.split(",")]
        except ValueError:
            raise UsageError(f"bad --times '{args.times}' (use e.g. 0,10,30,60)") from None
    for p in plots.render(r, out, snapshot_times_s=times):
        print(p)
    return 0


def register(sub: Any) -> None:
    """Add ``fleet review``, ``fleet metrics`` and ``fleet plot``."""
    rv = sub.add_parser("review", help="print a run's summary and open its recording in the Rerun viewer")
    rv.add_argument("run", type=Path, help="run directory (or its recording.rrd)")
    rv.add_argument("--no-viewer", action="store_true", help="only print the summary")
    rv.add_argument("--web", action="store_true", help="serve the recording to Rerun's web viewer (no display needed)")
    rv.add_argument("--bind", default="127.0.0.1", help="--web: the address to serve on (default 127.0.0.1 only)")
    rv.add_argument("--port", type=port, help="--web: the web viewer's port (default: a free one)")
    rv.set_defaults(fn=cmd_review)
    me = sub.add_parser("metrics", help="recompute a run's metrics from its recording alone")
    me.add_argument("recording", type=Path, help=".rrd file (or a run directory)")
    me.add_argument("--summary-json", type=out_file, help="write the recomputed summary here as JSON")
    me.add_argument(
        "--compare", type=Path, metavar="SUMMARY_JSON", help="check against a run's summary.json (exit 1 if different)"
    )
    me.set_defaults(fn=cmd_metrics)
    pl = sub.add_parser("plot", help="render thesis-style figures (PNG) from a run's recording")
    pl.add_argument("run", type=Path, help="run directory (or its recording.rrd), or a sweep directory")
    pl.add_argument("--out", type=out_dir, help="output directory (default <run-dir>/plots)")
    pl.add_argument("--times", help="snapshot times in seconds, e.g. 0,10,30,60")
    pl.add_argument("--metric", help="a sweep: the summary key to draw (default max_tracking_error_m)")
    pl.add_argument("--x", help="a sweep: the parameter along x (default: the first one that varies)")
    pl.add_argument("--by", help="a sweep: one line per value of this parameter (default: the next that varies)")
    pl.set_defaults(fn=cmd_plot)
