"""The ``fleet`` command line (``python launch.py`` is ``fleet run``): argument parsing,
one-line errors and exit codes over the layers below.

Every input error ends in one line on stderr and exit code 2, never a traceback: this
package alone raises :class:`UsageError`; the lower layers raise their own error types
(:class:`fleet.scenario.ScenarioError`, :class:`fleet.runtime.RunError`,
:class:`fleet.recording.tools.RecorderError`, :class:`fleet.recording.readback.ReadbackError`,
:class:`fleet.plugins.PluginError`), which :func:`main` maps to the same message and exit code.

Sub-commands: ``run`` (:mod:`fleet.cli.run`), ``scenarios`` and ``show`` (here), ``impair``
and every node kind's live tools such as ``camera`` (:mod:`fleet.cli.live`), ``review``,
``metrics`` and ``plot`` (:mod:`fleet.cli.review`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from fleet import plugins
from fleet import scenario as sc
from fleet.cli import bench, live, review, run, study, sweep
from fleet.cli.args import ONE_LINE_ERRORS, Parser, UsageError  # noqa: F401 (UsageError: the CLI's error type)
from fleet.nodes import onboard
from fleet.runtime import host
from fleet.wire import fast


def cmd_scenarios(args: argparse.Namespace) -> int:
    names = sc.names()
    width = max(map(len, names))
    for name in names:
        s = sc.load(name)
        print(f"{name:<{width}}  {s.run.robots:>3} robots {s.run.duration_s:>5g} s  {sc.describe(s)}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    s = sc.load(args.scenario)
    print(json.dumps(sc.to_dict(s), indent=2))
    for k, v in sc.check_design(s).items():
        print(f"# {k} = {v:.4g}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="fleet", description="Multi-process robot fleet emulator (Li 2013).")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=Parser)
    run.register(sub)
    sub.add_parser("scenarios", help="list the built-in scenarios").set_defaults(fn=cmd_scenarios)
    sh = sub.add_parser("show", help="print a scenario's resolved parameters and design numbers")
    sh.add_argument("scenario")
    sh.set_defaults(fn=cmd_show)
    live.register(sub)
    review.register(sub)
    sweep.register(sub)
    study.register(sub)
    bench.register(sub)
    return p


def _check_environment() -> None:
    """Refuse, in one line, an environment variable that chooses what cannot be:
    ``FLEET_WIRE`` and ``FLEET_ONBOARD`` (an unknown value, or ``c`` without the extension),
    ``FLEET_SERVICES_NICE`` (not a niceness)."""
    try:
        fast.check()
        onboard.kernel()
        host.services_nice()
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def main(argv: Sequence[str] | None = None) -> int:
    try:
        _check_environment()
        plugins.load()
        args = build_parser().parse_args(argv)
        return int(args.fn(args) or 0)
    except ONE_LINE_ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
