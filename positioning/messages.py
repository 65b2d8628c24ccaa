"""Messages of the positioning service (type ids 20-29).

Importing :mod:`positioning` registers them with :mod:`fleet.messages`.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import ClassVar

from fleet import keys
from fleet.messages import register

# one pose of a PoseBroadcast: (robot_id, capture_t_s, x, y, theta, sigma_pos_m,
# sigma_theta_rad, cameras) with ``cameras`` the bit mask of the cameras that saw it
Pose = tuple[int, float, float, float, float, float, float, int]


@register
@dataclass(frozen=True)
class PoseBroadcast:
    """The fusion center's broadcast: the newest pose of every vehicle seen since the last.

    Each pose carries its own capture time and the noise the fusion center expects of it;
    poses are sorted by ``robot_id``.
    """

    TYPE: ClassVar[int] = 20
    TOPIC: ClassVar[str] = keys.POSES
    tick: int
    t_s: float
    poses: tuple[Pose, ...]

    def pose_of(self, robot_id: int) -> Pose | None:
        i = bisect.bisect_left(self.poses, (robot_id,))
        if i < len(self.poses) and self.poses[i][0] == robot_id:
            return self.poses[i]
        return None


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
