"""``fleet run`` (``python launch.py``): a scenario over Zenoh, one process per node
(:mod:`fleet.runtime.launcher`; ``--connect``: the connecting side of a split run,
:mod:`fleet.runtime.multihost`), or all in this process (``--transport inproc``,
:mod:`fleet.runtime.inproc`) recorded by a :class:`fleet.recording.sink.RerunSink`."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from fleet import scenario as sc
from fleet.analysis import summary as report
from fleet.analysis.record import fits
from fleet.cli.args import DEFAULT_SCENARIO, UsageError, id_list, number_arg, out_file
from fleet.recording import node as recorder_node
from fleet.recording.sink import RerunSink
from fleet.recording.tools import NO_DISPLAY, RecorderError, check_url, display_available
from fleet.runtime import inproc, launcher, multihost
from fleet.runtime.rundir import new_run_dir
from fleet.scenario import Scenario, faults
from fleet.wire.messages import IMPAIRMENTS

NONNEG = number_arg(0.0)
POSITIVE = number_arg(0.0, lo_open=True)


def add_run_args(p: argparse.ArgumentParser) -> None:
    # scenario, --clock and --rate default to None so that --connect can tell them apart from
    # the defaults (cmd_run fills those in)
    p.add_argument("scenario", nargs="?", help=f"built-in name or .toml path (default {DEFAULT_SCENARIO})")
    p.add_argument("--robots", type=int, help="number of robots (overrides the scenario)")
    p.add_argument("--seed", type=int, help="random seed (initial poses, plants, radio, noise)")
    p.add_argument("--duration-s", type=float, help="simulated duration")
    p.add_argument("--transport", choices=("inproc", "zenoh"), default="zenoh")
    p.add_argument("--clock", choices=("lockstep", "realtime"), help="default lockstep")
    p.add_argument("--rate", type=float, help="realtime clock: sim seconds per wall second (default 1)")
    p.add_argument("--out", type=Path, help="run directory (default runs/<scenario>-<timestamp>/)")
    p.add_argument("--summary-json", type=out_file, help="write the summary here as JSON")
    g = p.add_argument_group("radio impairments (override the scenario)")
    g.add_argument("--loss", type=NONNEG, help="long-run loss probability")
    g.add_argument("--burst-len", type=NONNEG, help="mean burst length (1 = Bernoulli)")
    g.add_argument("--latency-ms", type=NONNEG)
    g.add_argument("--jitter-ms", type=NONNEG)
    g.add_argument("--range-m", type=NONNEG)
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND[:WHAT]@WHEN",
        help="a scheduled fault, added to the scenario's [[faults]] (repeatable): kill:robot-3@10s, "
        "restart:robot-3@15s, freeze:robot-5@12s-14s, partition:0-9|10-29@30s-40s, link:3-7@10s-20s, "
        "camera-off:2@20s-25s, positioning-off@20s-25s",
    )
    p.add_argument(
        "--hang-timeout-s",
        type=float,
        help="lockstep: a node silent this long after a tick is dropped as hung (run.hang_timeout_s, default 10)",
    )
    r = p.add_argument_group("recording")
    r.add_argument("--no-record", action="store_true", help="do not record to Rerun")
    r.add_argument("--viewer", action="store_true", help="spawn the Rerun viewer live")
    r.add_argument("--rerun-url", help="stream to a running viewer at this URL")
    n = p.add_argument_group("multi-host (one run split across machines; see README, Multi-host)")
    n.add_argument("--listen", action="append", default=[], help="Zenoh endpoint to listen on (router side)")
    n.add_argument(
        "--connect",
        action="append",
        default=[],
        help="the router side's endpoint: run --robot-ids of its run here (no scenario argument)",
    )
    n.add_argument(
        "--robot-ids",
        type=id_list,
        help="run only these robots here, e.g. 10-19 (router side: the others connect from other hosts)",
    )
    n.add_argument(
        "--join",
        type=Path,
        help="connecting side: the router side's <run dir>/join.json (its robots' credentials, the router's CA)",
    )
    n.add_argument("--tls-cert", type=Path, help="router side: its TLS certificate chain (PEM) for tls/ endpoints")
    n.add_argument("--tls-key", type=Path, help="router side: the key of --tls-cert (PEM)")
    n.add_argument(
        "--tls-ca",
        type=Path,
        help="the CA certificate (PEM) the router's certificate chains to (default: the run's own CA, in join.json)",
    )
    n.add_argument(
        "--no-access-control",
        action="store_true",
        help="no access control at the router (processes still authenticate); not with --listen",
    )
    n.add_argument(
        "--wait-s",
        type=POSITIVE,
        help="router side: how long to wait for the remote robots (default 300); "
        "connecting side: for the router's answer (default 60)",
    )


def resolve_scenario(args: argparse.Namespace) -> sc.Scenario:
    """The scenario with the command line's overrides applied (validated again)."""
    s = sc.load(args.scenario or DEFAULT_SCENARIO)
    run: dict[str, Any] = {}
    if args.robots is not None:
        run["robots"] = args.robots
    if args.seed is not None:
        run["seed"] = args.seed
    if args.duration_s is not None:
        run["duration_s"] = args.duration_s
    if getattr(args, "hang_timeout_s", None) is not None:
        run["hang_timeout_s"] = args.hang_timeout_s
    radio = {k: getattr(args, k) for k in IMPAIRMENTS if getattr(args, k) is not None}
    over: dict[str, Any] = {k: v for k, v in (("run", run), ("radio", radio)) if v}
    specs = getattr(args, "fault", None) or []
    if specs:
        try:
            extra = [sc.to_dict(faults.parse(spec)) for spec in specs]
        except faults.FaultError as exc:
            raise UsageError(str(exc)) from None
        over["faults"] = sc.to_dict(s.faults) + extra
    return s.replace(**over) if over else s


def cmd_run(args: argparse.Namespace) -> int:
    if args.connect:  # the connecting side of a split run: the router side says what to run
        return multihost.connect_main(args)
    args.clock = args.clock or "lockstep"
    args.rate = 1.0 if args.rate is None else args.rate
    s = resolve_scenario(args)
    fits(s)  # a record this machine cannot hold: said before anything is created
    if args.transport == "inproc" and (args.listen or args.robot_ids is not None):
        raise UsageError("--transport inproc runs the whole fleet in one process: drop --listen/--robot-ids")
    if args.transport == "inproc":
        if args.clock != "lockstep":
            raise UsageError("--transport inproc runs only with --clock lockstep")
        return _run_inproc(s, args)
    if not args.no_record:
        check_recording(args)  # before anything is created
    return launcher.main(s, args, extra_kinds=() if args.no_record else (recorder_node.KIND,), linger=True)


def _run_inproc(s: sc.Scenario, args: argparse.Namespace) -> int:
    seed = s.run.seed
    new_dir = args.out is None or not args.out.exists()
    run_dir = None
    try:
        run_dir = new_run_dir(s.name, args.out)
        sink = sink_for_run(
            s,
            seed,
            run_dir,
            record=not args.no_record,
            viewer=args.viewer,
            url=args.rerun_url,
            info={"transport": "inproc", "clock": "lockstep"},
        )
    except RecorderError:
        if run_dir is not None and new_dir and not any(run_dir.iterdir()):
            run_dir.rmdir()
        raise
    wall = None
    try:
        with sigterm_exits():  # SIGTERM, like Ctrl-C, still closes the recording
            rec, wall = record_inproc(s, seed, sink)
    except (KeyboardInterrupt, SystemExit):
        if sink is not None and sink.rrd_path is not None:
            print(
                f"interrupted at t = {sink.last_tick * s.run.tick_s:g} s; the recording so far is in {run_dir}", file=sys.stderr
            )
        raise
    finally:
        if sink is not None:
            sink.close(wall)
    summ = report.summary(rec, transport="inproc", clock="lockstep", seed=seed, wall_s=wall)
    print(report.table(summ))
    report.write_json(summ, run_dir / "summary.json")
    if args.summary_json:
        report.write_json(summ, args.summary_json)
    if sink is not None and sink.rrd_path is not None:
        print(f"run directory {run_dir} (recording.rrd, summary.json); review with: fleet review {run_dir}")
    return 0


def record_inproc(s: Scenario, seed: int, sink: RerunSink | None) -> tuple[Any, float]:
    """Run in process with ``sink`` observing every tick (and the nodes' final counters)."""

    sched = faults.schedule(s)

    def on_tick(k: int, msgs: list[Any]) -> None:
        for change, spec in sched.changes(k):
            print(
                f"t = {k * s.run.tick_s:g} s (tick {k}): fault {'begins' if change == 'start' else 'ends'}: {spec}",
                file=sys.stderr,
            )
        if sink is not None:
            sink.observe(k, msgs)
        _check_stop()

    rec, wall = inproc.run(s, seed, on_tick=on_tick)
    if sink is not None:
        final = [st for _, st in sorted(rec.stats.items()) if st.tick < 0]
        if final:
            sink.observe(s.ticks - 1, final)
    return rec, wall


def sink_for_run(
    s: Scenario,
    seed: int,
    run_dir: Path,
    *,
    record: bool = True,
    viewer: bool = False,
    url: str | None = None,
    recording_id: str | None = None,
    info: dict[str, Any] | None = None,
) -> RerunSink | None:
    """The sink a run's command line asks for, or None (``--no-record`` and no live view)."""
    if not (record or viewer or url):
        return None
    return RerunSink(
        s,
        rrd_path=run_dir / "recording.rrd" if record else None,
        url=url,
        spawn_viewer=viewer,
        recording_id=recording_id,
        seed=seed,
        info=info,
    )


_STOP: list[int] = []  # the signal that asked an in-process run to stop


@contextmanager
def sigterm_exits() -> Iterator[None]:
    """Inside: SIGINT and SIGTERM only note the request; the run loop raises at the next tick.

    A signal handler that raised directly could land inside a callback whose exceptions
    Python ignores ("Exception ignored in ..."), and the run would carry on. The loop
    (:func:`record_inproc`) raises ``KeyboardInterrupt`` (SIGINT) or ``SystemExit(128 +
    signum)`` (SIGTERM) between ticks, so ``finally`` blocks run and the recording is closed.
    """

    def _note(signum: int, frame: Any) -> None:
        _STOP.append(signum)

    try:
        old = {sig: signal.signal(sig, _note) for sig in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread
        yield
        return
    _STOP.clear()
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _check_stop() -> None:
    if _STOP:
        sig = _STOP[0]
        if sig == signal.SIGINT:
            raise KeyboardInterrupt
        raise SystemExit(128 + sig)


def check_recording(args: argparse.Namespace) -> None:
    """Refuse, in one line, a viewer without a display or a viewer URL nothing listens at."""
    if args.viewer and not display_available():
        raise RecorderError(NO_DISPLAY)
    if args.rerun_url:
        check_url(args.rerun_url)


def register(sub: Any) -> None:
    r = sub.add_parser("run", help="run a scenario")
    add_run_args(r)
    r.set_defaults(fn=cmd_run)
