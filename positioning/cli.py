"""``fleet camera <id|all> on|off``: switch a ceiling camera of a running fleet, live.

The command sends a :class:`positioning.messages.CameraCommand` to the run's launcher,
which forwards it to the positioning service at the next tick (or at ``--at-s``), inside
the lockstep barrier like every control message. Scheduled switches belong in the
scenario (``[positioning] events``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from positioning.messages import CameraCommand


def _camera_id(text: str) -> int:
    if text == "all":
        return -1
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a camera id: '{text}' (an integer from 0, or 'all')") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"camera ids start at 0: '{text}'")
    return v


def cmd_camera(args: argparse.Namespace) -> int:
    from fleet import transport
    from fleet.cli import UsageError
    from fleet.launcher import find_run

    msg = CameraCommand(args.camera, args.state == "on")
    endpoint, run = find_run(args)
    try:
        transport.send_control(msg, connect=endpoint, run=run, at_s=args.at_s)
    except Exception as exc:  # zenoh.ZError: nothing listens there
        reason = str(exc).splitlines()[0].split("  at ")[0] if str(exc) else type(exc).__name__
        raise UsageError(f"fleet camera: cannot reach {endpoint}: {reason}") from None
    which = "every camera" if args.camera < 0 else f"camera {args.camera}"
    when = "at the next tick" if args.at_s is None else f"at t = {args.at_s:g} s"
    print(f"sent to run {run} ({endpoint}): {which} {args.state} {when}")
    return 0


def register(sub: Any) -> None:
    """Add ``fleet camera`` to the ``fleet`` command line."""
    from fleet.launcher import number_arg

    p = sub.add_parser("camera", help="switch a ceiling camera of a running fleet on or off, live")
    p.add_argument("camera", type=_camera_id, help="camera id (0.. in the layout's order) or 'all'")
    p.add_argument("state", choices=("on", "off"))
    p.add_argument("--at-s", type=number_arg(0.0), help="apply at this sim time (default: the next tick)")
    p.add_argument("--run-dir", type=Path, help="the run's directory (default: the newest live run in runs/)")
    p.add_argument("--connect", help="the run's router endpoint, e.g. tcp/127.0.0.1:7447 (default: from run.json)")
    p.add_argument("--run", help="the run id (default: from run.json)")
    p.set_defaults(fn=cmd_camera)
