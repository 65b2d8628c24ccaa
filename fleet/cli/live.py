"""Live tools of a running fleet: ``fleet impair`` (the radio) and every node kind's own
tools (``fleet camera`` of the positioning service, a plug-in's). Each sends one control
message; the run's launcher forwards it inside the lockstep barrier at the next tick (or at
``--at-s``), so every node applies it at the same tick."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from fleet import nodes
from fleet.cli.args import UsageError, number_arg
from fleet.runtime import control
from fleet.wire import messages as m


def _send(what: str, msg: Any, args: argparse.Namespace) -> str:
    endpoint, run = control.send(
        msg,
        run_dir=args.run_dir,
        connect=args.connect,
        run=args.run,
        at_s=args.at_s,
        credentials=args.credentials,
        tls_ca=args.tls_ca,
    )
    when = "at the next tick" if args.at_s is None else f"at t = {args.at_s:g} s"
    return f"sent to run {run} ({endpoint}), applied {when}: {what}"


def cmd_impair(args: argparse.Namespace) -> int:
    vals = {k: getattr(args, k) for k in m.IMPAIRMENTS}
    if args.link is not None:
        extra = [k for k, v in vals.items() if v is not None and k not in ("loss", "latency_ms")]
        if extra or (vals["loss"] is None and vals["latency_ms"] is None):
            raise UsageError("fleet impair --link A-B: give --loss and/or --latency-ms (and nothing else)")
        a, b = args.link
        loss, lat = (-1.0 if vals[k] is None else vals[k] for k in ("loss", "latency_ms"))
        what = f"link {a}-{b}: " + ", ".join(f"{k}={vals[k]:g}" for k in ("loss", "latency_ms") if vals[k] is not None)
        print(_send(what, m.LinkImpair(a, b, loss, lat), args))
        return 0
    if vals["loss"] is not None and vals["loss"] >= 1.0:
        raise UsageError("fleet impair: --loss must be < 1 for the whole radio (1 only on a --link)")
    if all(v is None for v in vals.values()):
        flags = ", ".join("--" + k.replace("_", "-") for k in m.IMPAIRMENTS)
        raise UsageError(f"fleet impair: nothing to change (give one of {flags})")
    msg = m.Impair(**{k: (-1.0 if v is None else v) for k, v in vals.items()})
    print(_send(", ".join(f"{k}={v:g}" for k, v in vals.items() if v is not None), msg, args))
    return 0


def _link(text: str) -> tuple[int, int]:
    a, _, b = text.partition("-")
    try:
        ids = int(a), int(b)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a link is two robot ids, e.g. 3-7; got '{text}'") from None
    if ids[0] == ids[1] or min(ids) < 0:
        raise argparse.ArgumentTypeError(f"a link is two different robot ids, e.g. 3-7; got '{text}'")
    return ids


def _tool_command(tool: nodes.Tool) -> Any:
    def run(args: argparse.Namespace) -> int:
        print(_send(tool.describe(args), tool.message(args), args))
        return 0

    return run


def _reach(p: argparse.ArgumentParser) -> None:
    """The arguments every live tool shares: when, and which run."""
    p.add_argument("--at-s", type=number_arg(0.0), help="apply at this sim time (default: the next tick)")
    p.add_argument("--run-dir", type=Path, help="the run's directory (default: the newest live run in runs/)")
    p.add_argument("--connect", help="the run's router endpoint, e.g. tcp/127.0.0.1:7447 (default: from run.json)")
    p.add_argument("--run", help="the run id (default: from run.json)")
    p.add_argument("--credentials", type=Path, help="the tool's credentials (default: the run's auth/tool.json)")
    p.add_argument("--tls-ca", type=Path, help="the CA of the router's TLS certificate (default: from run.json)")


def register(sub: Any) -> None:
    p = sub.add_parser("impair", help="change the radio of a running fleet, live")
    p.add_argument("--link", type=_link, metavar="A-B", help="only the link between robots A and B, both ways")
    p.add_argument("--loss", type=number_arg(0.0, 1.0), help="long-run loss probability (< 1, but 1 on a --link)")
    p.add_argument("--burst-len", type=number_arg(1.0), help="mean burst length (1 = Bernoulli)")
    p.add_argument("--latency-ms", type=number_arg(0.0))
    p.add_argument("--jitter-ms", type=number_arg(0.0))
    p.add_argument("--range-m", type=number_arg(0.0))
    _reach(p)
    p.set_defaults(fn=cmd_impair)
    for kind in nodes.kinds():
        for tool in kind.tools:
            t = sub.add_parser(tool.name, help=tool.help)
            tool.add_arguments(t)
            _reach(t)
            t.set_defaults(fn=_tool_command(tool))
