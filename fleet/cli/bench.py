"""``fleet bench``: the benchmarks (:mod:`fleet.bench`), one sub-command each: ``inproc``,
``scale`` (alias ``runtime``), ``floor``, ``latency``, ``overhead``, ``fanout``, ``recorder``,
``soak`` and ``claims``. Each prints its markdown table; ``--json FILE`` also writes the report
(every measured number and what the table derives from them, the core count and the load
average) as JSON. ``fleet bench --quick [--json FILE]`` runs every one of them at tiny sizes
(a check that they all work, well under a minute on 2 idle cores; its numbers mean nothing)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fleet.bench import claims, fanout, floor, inproc, jsonable, latency, machine, overhead, recorder, runtime, soak
from fleet.cli.args import Parser, UsageError, id_list, number_arg, out_file
from fleet.nodes import onboard
from fleet.wire import fast

POSITIVE = number_arg(0.0, lo_open=True)
CLOCKS = ("lockstep", "realtime")


def size_list(text: str) -> list[int]:
    """An argparse type: robot counts like ``10,30,100`` (each >= 1)."""
    try:
        out = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad size list '{text}' (use e.g. 10,30,100)") from None
    if any(n < 1 for n in out):
        raise argparse.ArgumentTypeError(f"sizes must be >= 1: '{text}'")
    return out


def count(lo: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``lo``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: '{text}'") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be >= {lo}: '{text}'")
        return v

    return parse


def clock_list(text: str) -> list[str]:
    out = text.split(",")
    bad = [c for c in out if c not in CLOCKS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown clock '{bad[0]}' (choose from {', '.join(CLOCKS)})")
    return out


def choice_list(what: str, choices: tuple[str, ...]) -> Callable[[str], list[str]]:
    """An option's parser: distinct values of ``choices``, comma-separated."""

    def parse(text: str) -> list[str]:
        out = text.split(",")
        bad = [c for c in out if c not in choices]
        if bad or len(set(out)) != len(out):
            raise argparse.ArgumentTypeError(f"{what}: {text!r} (choose distinct ones from {', '.join(choices)})")
        return out

    return parse


def row_list(text: str) -> list[str]:
    out = text.split(",")
    bad = [r for r in out if r not in claims.ROWS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown row '{bad[0]}' (choose from {', '.join(claims.ROWS)})")
    return out


def _done(report: dict[str, Any], render: Callable[[dict[str, Any]], str], args: argparse.Namespace) -> int:
    report.setdefault("machine", machine())
    print(render(report))
    return _write(report, args)


def _write(report: dict[str, Any], args: argparse.Namespace) -> int:
    """Write ``report`` to ``--json FILE`` if given; the exit code."""
    if args.json is not None:
        args.json.write_text(json.dumps(jsonable(report), indent=1) + "\n")
    return 0


def cmd_inproc(args: argparse.Namespace) -> int:
    return _done(inproc.main(args.sizes, args.repeats, args.duration_s), inproc.render, args)


def cmd_scale(args: argparse.Namespace) -> int:
    report = runtime.main(
        args.sizes,
        args.clocks,
        args.duration_s,
        args.check_equivalence,
        args.repeats,
        tuple(args.onboard),
        args.record,
        tuple(args.wire),
        tuple(args.services_nice),
    )
    return _done(report, runtime.render, args)


def cmd_fanout(args: argparse.Namespace) -> int:
    return _done(fanout.main(args.sizes, args.duration_s, args.cell_m), fanout.render, args)


def cmd_recorder(args: argparse.Namespace) -> int:
    return _done(recorder.main(args.robots, args.duration_s, args.memory_ticks), recorder.render, args)


def cmd_soak(args: argparse.Namespace) -> int:
    return _done(soak.main(args.robots, args.duration_s, args.impair_every_s, args.sample_every_s), soak.render, args)


def cmd_claims(args: argparse.Namespace) -> int:
    return _done(claims.main(args.rows, args.seeds, args.from_json), claims.render, args)


def cmd_floor(args: argparse.Namespace) -> int:
    return _done(
        floor.main(args.sizes, args.duration_s, args.repeats, not args.no_profile, tuple(args.clocks)), floor.render, args
    )


def cmd_latency(args: argparse.Namespace) -> int:
    return _done(latency.main(args.pings, args.repeats), latency.render, args)


def cmd_overhead(args: argparse.Namespace) -> int:
    return _done(overhead.main(args.sizes, args.duration_s, args.repeats), overhead.render, args)


# every benchmark at tiny sizes: (name, module, its main at those sizes)
QUICK: tuple[tuple[str, Any, Callable[[], dict[str, Any]]], ...] = (
    ("inproc", inproc, lambda: inproc.main([3, 6], 1, 1.0)),
    ("scale", runtime, lambda: runtime.main([3], ["lockstep", "realtime"], 1.0, check_equivalence=True)),
    ("floor", floor, lambda: floor.main([3], 1.0, 1, True)),
    ("latency", latency, lambda: latency.main(100, 1)),
    ("overhead", overhead, lambda: overhead.main([3], 1.0, 1)),
    ("fanout", fanout, lambda: fanout.main([3], 0.5)),
    ("recorder", recorder, lambda: recorder.main([3], 0.5, 500)),
    ("soak", soak, lambda: soak.main(2, 2.0, 1.0, 0.5)),
    ("claims", claims, lambda: claims.main(["flock"], [0], duration_s=1.0)),
)


def quick() -> dict[str, Any]:
    """Every benchmark at tiny sizes; one report holding each one's."""
    at_start = machine()
    reports = {}
    for name, mod, fn in QUICK:
        r = fn()
        r.setdefault("machine", machine())
        reports[name] = r
        print(mod.render(r) + "\n")
    return {
        "benchmark": "quick",
        "command": "fleet bench --quick",
        "machine_at_start": at_start,
        "machine": machine(),
        "reports": reports,
    }


def cmd_quick(args: argparse.Namespace) -> int:
    if not args.quick:
        raise UsageError("fleet bench: choose a benchmark (fleet bench --help) or --quick")
    return _write(quick(), args)


def register(sub: Any) -> None:
    b = sub.add_parser(
        "bench", help="benchmarks: in-process throughput, runtime scaling, radio fan-out, recorder cost, Chapter 4 claims"
    )
    b.add_argument("--quick", action="store_true", help="run every benchmark at tiny sizes (a check that they work)")
    b.add_argument("--json", type=out_file, metavar="FILE", help="with --quick: write every report here as JSON")
    b.set_defaults(fn=cmd_quick)
    bs = b.add_subparsers(dest="bench", parser_class=Parser)

    def add(
        name: str, mod: Any, fn: Callable[[argparse.Namespace], int], aliases: tuple[str, ...] = ()
    ) -> argparse.ArgumentParser:
        doc = mod.__doc__ or ""
        p = bs.add_parser(
            name,
            aliases=list(aliases),
            help=doc.split(":", 1)[-1].split(".")[0].strip(),
            description=doc,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        p.add_argument("--json", type=out_file, metavar="FILE", help="also write the report here as JSON")
        p.set_defaults(fn=fn)
        return p

    p = add("inproc", inproc, cmd_inproc)
    p.add_argument("--repeats", type=count(1), default=3, help="runs of each size, interleaved (default 3)")
    p.add_argument("--duration-s", type=POSITIVE, default=10.0, help="simulated seconds (default 10)")
    p.add_argument("--sizes", type=size_list, default=[30, 100], help="robot counts; the first is the base (default 30,100)")

    p = add("scale", runtime, cmd_scale, aliases=("runtime",))
    p.add_argument("--sizes", type=size_list, default=[10, 30, 60, 100], help="robot counts (default 10,30,60,100)")
    p.add_argument("--clocks", type=clock_list, default=list(CLOCKS), help="default lockstep,realtime")
    p.add_argument("--duration-s", type=POSITIVE, default=20.0, help="simulated seconds (default 20)")
    p.add_argument(
        "--check-equivalence",
        action="store_true",
        help="also compare the 10-robot acceptance run's trajectory hash over Zenoh and in process",
    )
    p.add_argument("--repeats", type=count(1), default=1, help="runs of each row, interleaved; the median is shown (default 1)")
    p.add_argument("--record", action="store_true", help="with the recorder (its .rrd is deleted after each run)")
    p.add_argument(
        "--onboard",
        type=choice_list("onboard loops", onboard.CHOICES),
        default=["auto"],
        help="the robots' onboard loops to run side by side: c, python or auto (default auto; c,python gives their ratios)",
    )
    p.add_argument(
        "--wire",
        type=choice_list("wire paths", fast.CHOICES),
        default=["auto"],
        help="every process's per-sample path (signing, decoding) to run side by side: c, python or auto "
        "(default auto; c,python gives their ratios; with --onboard, every pair: two in all for ratios)",
    )
    p.add_argument(
        "--services-nice",
        type=choice_list("niceness values", tuple(str(i) for i in range(20))),
        default=["0"],
        help="how much nicer than the launcher the positioning service and the target run, side by side "
        "(default 0; 0,5 gives the ratios of the launcher's priority over the vehicles')",
    )

    p = add("floor", floor, cmd_floor)
    p.add_argument("--sizes", type=size_list, default=[10, 30, 100], help="robot counts (default 10,30,100)")
    p.add_argument("--duration-s", type=POSITIVE, default=20.0, help="simulated = wall seconds (default 20)")
    p.add_argument("--repeats", type=count(1), default=1, help="runs of each size, interleaved (default 1)")
    p.add_argument(
        "--clocks",
        type=choice_list("clocks", floor.CLOCKS),
        default=list(floor.CLOCKS),
        help="the floor of which clocks, each beside the emulator on it (default realtime,lockstep)",
    )
    p.add_argument("--no-profile", action="store_true", help="skip the profiled run that splits a robot's CPU into parts")

    p = add("latency", latency, cmd_latency)
    p.add_argument("--pings", type=count(10), default=1000, help="round trips per path and run (default 1000)")
    p.add_argument("--repeats", type=count(1), default=3, help="runs (default 3)")

    p = add("overhead", overhead, cmd_overhead)
    p.add_argument("--sizes", type=size_list, default=[10, 30], help="robot counts (default 10,30)")
    p.add_argument("--duration-s", type=POSITIVE, default=10.0, help="simulated seconds (default 10)")
    p.add_argument("--repeats", type=count(1), default=3, help="runs of each size and transport, interleaved (default 3)")

    p = add("fanout", fanout, cmd_fanout)
    p.add_argument("--sizes", type=size_list, default=[10, 30, 100], help="robot counts (default 10,30,100)")
    p.add_argument("--duration-s", type=POSITIVE, default=20.0, help="simulated seconds (default 20)")
    p.add_argument("--cell-m", type=POSITIVE, default=8.0, help="cell size of the run with cells (default 8)")

    p = add("recorder", recorder, cmd_recorder)
    p.add_argument("--robots", type=size_list, default=[10, 30, 100], help="robot counts (default 10,30,100)")
    p.add_argument("--duration-s", type=POSITIVE, default=20.0, help="simulated seconds recorded (default 20)")
    p.add_argument("--memory-ticks", type=count(1), default=6000, help="ticks replayed in all for the memory (default 6000)")

    p = add("soak", soak, cmd_soak)
    p.add_argument("--robots", type=count(1), default=10, help="robot processes (default 10)")
    p.add_argument("--duration-s", type=POSITIVE, default=3600.0, help="simulated = wall seconds (default 3600)")
    p.add_argument("--impair-every-s", type=POSITIVE, default=60.0, help="a live radio change this often (default 60)")
    p.add_argument("--sample-every-s", type=POSITIVE, default=10.0, help="memory and files sampled this often (default 10)")

    p = add("claims", claims, cmd_claims)
    p.add_argument("--seeds", type=id_list, default=id_list("0-4"), help="e.g. 0-4 (default)")
    p.add_argument("--rows", type=row_list, default=list(claims.ROWS), help=f"default {','.join(claims.ROWS)}")
    p.add_argument(
        "--from-json",
        type=Path,
        action="append",
        default=[],
        help="render saved results (a --json report) instead of running; repeatable",
    )
