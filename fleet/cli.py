"""The ``fleet`` command line (``python launch.py`` is ``fleet run``).

Every input error ends in one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any, Sequence

from fleet import scenario as sc

DEFAULT_SCENARIO = "ch4-flock-30"


class UsageError(Exception):
    """Bad command-line input; reported as one line, exit 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        raise UsageError(f"{self.prog}: {message}")


def _robot_ids(text: str) -> list[int]:
    out: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.partition("-")
            out.extend(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad robot id list '{text}' (use e.g. 0-9,12)") from None
    return out


def _nonneg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: '{text}'") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0: '{text}'")
    return v


def _positive(text: str) -> float:
    v = _nonneg(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0: '{text}'")
    return v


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
    p.add_argument("--summary-json", type=Path, help="write the summary here as JSON")
    g = p.add_argument_group("radio impairments (override the scenario)")
    g.add_argument("--loss", type=_nonneg, help="long-run loss probability")
    g.add_argument("--burst-len", type=_nonneg, help="mean burst length (1 = Bernoulli)")
    g.add_argument("--latency-ms", type=_nonneg)
    g.add_argument("--jitter-ms", type=_nonneg)
    g.add_argument("--range-m", type=_nonneg)
    r = p.add_argument_group("recording")
    r.add_argument("--no-record", action="store_true", help="do not record to Rerun")
    r.add_argument("--viewer", action="store_true", help="spawn the Rerun viewer live")
    r.add_argument("--rerun-url", help="stream to a running viewer at this URL")
    n = p.add_argument_group("multi-host (one run split across machines; see README, Multi-host)")
    n.add_argument("--listen", action="append", default=[], help="Zenoh endpoint to listen on (router side)")
    n.add_argument("--connect", action="append", default=[],
                   help="the router side's endpoint: run --robot-ids of its run here (no scenario argument)")
    n.add_argument("--robot-ids", type=_robot_ids,
                   help="run only these robots here, e.g. 10-19 (router side: the others connect from other hosts)")
    n.add_argument("--wait-s", type=_positive,
                   help="router side: how long to wait for the remote robots (default 300); "
                        "connecting side: for the router's answer (default 60)")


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
    radio = {k: getattr(args, k) for k in ("loss", "burst_len", "latency_ms", "jitter_ms", "range_m") if getattr(args, k) is not None}
    over = {k: v for k, v in (("run", run), ("radio", radio)) if v}
    return s.replace(**over) if over else s


def cmd_run(args: argparse.Namespace) -> int:
    if args.connect:  # the connecting side of a split run: the router side says what to run
        from fleet import multihost

        return multihost.connect_main(args)
    args.clock = args.clock or "lockstep"
    args.rate = 1.0 if args.rate is None else args.rate
    s = resolve_scenario(args)
    if args.transport == "inproc" and (args.listen or args.robot_ids is not None):
        raise UsageError("--transport inproc runs the whole fleet in one process: drop --listen/--robot-ids")
    if args.transport == "inproc":
        if args.clock != "lockstep":
            raise UsageError("--transport inproc runs only with --clock lockstep")
        return _run_inproc(s, args)
    from fleet import launcher

    return launcher.main(s, args)


def _run_inproc(s: sc.Scenario, args: argparse.Namespace) -> int:
    from fleet import recorder, report

    seed = s.run.seed
    new_dir = args.out is None or not args.out.exists()
    run_dir = None
    try:
        run_dir = recorder.make_run_dir(s, args.out)
        sink = recorder.sink_for_run(s, seed, run_dir, record=not args.no_record, viewer=args.viewer, url=args.rerun_url,
                                     info={"transport": "inproc", "clock": "lockstep"})
    except recorder.RecorderError as exc:
        if run_dir is not None and new_dir and not any(run_dir.iterdir()):
            run_dir.rmdir()
        raise UsageError(str(exc)) from None
    wall = None
    try:
        with recorder.sigterm_exits():  # SIGTERM, like Ctrl-C, still closes the recording
            rec, wall = recorder.record_inproc(s, seed, sink)
    except (KeyboardInterrupt, SystemExit):
        if sink is not None and sink.rrd_path is not None:
            print(f"interrupted at t = {sink.last_tick * s.run.tick_s:g} s; the recording so far is in {run_dir}", file=sys.stderr)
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


def cmd_scenarios(args: argparse.Namespace) -> int:
    names = sc.builtin_names()
    width = max(map(len, names))
    for name in names:
        s = sc.load(name)
        print(f"{name:<{width}}  {s.run.robots:>3} robots {s.run.duration_s:>5g} s  {sc.describe(s)}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    s = sc.load(args.scenario)
    import json

    print(json.dumps(dataclasses.asdict(s), indent=2))
    for k, v in sc.check_design(s).items():
        print(f"# {k} = {v:.4g}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fleet", description="Multi-process robot fleet emulator (Li 2013, Chapter 4).")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="run a scenario")
    add_run_args(r)
    r.set_defaults(fn=cmd_run)
    sub.add_parser("scenarios", help="list the built-in scenarios").set_defaults(fn=cmd_scenarios)
    sh = sub.add_parser("show", help="print a scenario's resolved parameters and design numbers")
    sh.add_argument("scenario")
    sh.set_defaults(fn=cmd_show)
    for register in _extensions():
        register(sub)
    return p


def _extensions() -> list[Any]:
    """Sub-commands that live beside their subsystems (each module's ``register(sub)``)."""
    from fleet import launcher, recorder
    from positioning import cli as positioning_cli

    return [launcher.register, recorder.register, positioning_cli.register]


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return int(args.fn(args) or 0)
    except (UsageError, sc.ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    # run the imported module's main, so extensions raise the same UsageError class
    from fleet.cli import main as _main

    sys.exit(_main())
