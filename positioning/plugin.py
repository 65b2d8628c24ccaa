"""The positioning service as a plug-in of the fleet (entry point ``fleet.plugins``):
its scenario table ``[positioning]``, its messages, its node kind, the outlines of its
cameras' tiles for the arena view and its live tool ``fleet camera <id|all> on|off``.

``fleet camera`` sends a :class:`positioning.messages.CameraCommand` to the run's launcher,
which forwards it to the positioning service at the next tick (or at ``--at-s``), inside the
lockstep barrier like every control message. Scheduled switches belong in the scenario
(``[positioning] events``).
"""

from __future__ import annotations

import argparse
from typing import Any

from fleet import nodes
from fleet import scenario as sc
from fleet.scenario import faults
from positioning.cameras import layout
from positioning.messages import CameraCommand
from positioning.service import PositioningNode
from positioning.spec import PositioningSpec, validate_positioning

NODE_ID = 1  # node id of the service (the target is 0, robots 2 + i)
ORDER = 1  # ticks after the target, before the robots


def _validate(p: PositioningSpec) -> None:
    validate_positioning(p, sc.ScenarioError)


def _check_faults(s: Any) -> None:
    """Scheduled ``camera-off`` faults name cameras of the layout."""
    n = s.positioning.n_cameras
    for f in s.faults:
        if f.kind == "camera-off" and f.camera >= n:
            raise sc.ScenarioError(f"fault '{faults.describe(f)}': no camera {f.camera} (the layout has {n}: 0-{n - 1})")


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


def _camera_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("camera", type=_camera_id, help="camera id (0.. in the layout's order) or 'all'")
    p.add_argument("state", choices=("on", "off"))


def _camera_message(args: argparse.Namespace) -> CameraCommand:
    return CameraCommand(args.camera, args.state == "on")


def _camera_describe(args: argparse.Namespace) -> str:
    return f"{'every camera' if args.camera < 0 else f'camera {args.camera}'} {args.state}"


def _outlines(s: Any) -> dict[str, list[list[tuple[float, float]]]]:
    tiles = [list(c.footprint()) for c in layout(s.positioning) if c.footprint()]
    return {"cameras": tiles} if tiles else {}


sc.register_section("positioning", PositioningSpec, _validate, _check_faults)
nodes.register(
    nodes.Kind(
        "positioning",
        build=lambda s, seed, index, ctx: PositioningNode(s, seed),
        count=lambda s: 1,
        node_id0=NODE_ID,
        order=ORDER,
        outlines=_outlines,
        tools=(
            nodes.Tool(
                "camera",
                "switch a ceiling camera of a running fleet on or off, live",
                _camera_arguments,
                _camera_message,
                _camera_describe,
            ),
        ),
    )
)
