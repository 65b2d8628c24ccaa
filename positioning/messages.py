"""Messages of the positioning service (type ids 21-29; the fixes every robot reads
are :class:`fleet.wire.messages.PoseFix`).

Importing this module registers them with :mod:`fleet.wire.messages`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from fleet.wire import keys
from fleet.wire.messages import register


@register
@dataclass(frozen=True)
class CameraCommand:
    """Live switch of a camera (``camera`` = -1: every camera); ``fleet camera 2 off``."""

    TYPE: ClassVar[int] = 21
    TOPIC: ClassVar[str] = keys.CAMERA_CONTROL
    camera: int
    on: bool


@register
@dataclass(frozen=True)
class CameraStatus:
    """Which cameras are on (bit mask) and whether the service runs; sent on every change."""

    TYPE: ClassVar[int] = 22
    TOPIC: ClassVar[str] = keys.CAMERAS
    tick: int
    t_s: float
    on_mask: int
    service_on: bool


@register
@dataclass(frozen=True)
class PositioningStats:
    """Cumulative counters of the service (sent at the end of a run)."""

    TYPE: ClassVar[int] = 23
    TOPIC: ClassVar[str] = keys.POSITIONING_STATS
    tick: int
    frames: int  # frames taken (cameras on, service running)
    detections: int
    missed: int  # vehicles in a tile the detector missed
    mixups: int  # detections labelled with another vehicle's id
    conflicts: int  # overlapping detections of one id that disagreed (one kept)
    broadcasts: int
    poses_sent: int
