"""Small-UAV kinematics, relative kinematics and gimbaled camera, Chapter 2, eqs. (2.1)-(2.4).

Conventions (Section 2.2): the inertial frame {I} has x east, y north, z up; the heading
``psi`` is measured from north, positive clockwise, so the UAV moves as (2.1)

    x' = V_g sin psi,   y' = V_g cos psi,   psi' = omega,

at constant altitude ``h`` above the target. The target obeys the same kinematics with
speed ``V_t`` and heading ``psi_t``; :class:`UAVState` and :func:`step` serve for both.

Relative geometry (Fig. 2.1b): the line of sight (LOS) runs from the UAV's ground
projection to the target, with heading ``theta`` (the phase angle of (2.31c)) and length
``rho``; ``lambda_p`` is the LOS rotated counter-clockwise by 90 deg and ``eta`` is the
angle from ``lambda_p`` to the velocity, clockwise positive:

    eta = psi - theta + pi/2.

``eta = 0`` is a clockwise orbit with the target on the right wing. Differentiating the
geometry gives (2.2) with the signs the text lost:

    eta' = psi' - (V_g cos eta - V_t cos(psi_t - (psi - eta))) / rho          (2.2a)
    rho' = -V_g sin eta + V_t sin(psi_t - (psi - eta))                         (2.2b)
    theta' = (V_g cos eta - V_t cos(psi_t - (psi - eta))) / rho                (2.31c)

For a static target these are (2.15) and (2.31). In the frame fixed on a target moving
at constant velocity (2.19)-(2.20) the same formulas hold with ``V_g -> V_r``, ``psi ->
psi_r`` and ``V_t = 0``, where ``V_r = V_g - V_t`` (vectors); see :func:`target_frame_state`.

Camera (2.3)-(2.4). Body frame {B}: x forward, y right, z down; Euler angles ZYX (yaw,
pitch, roll) from a local north-east-down frame. Gimbal: pan about body z, then tilt
about the panned y axis (tilt = -pi/2 looks straight down). Camera frame {C}: x_c along
the optical axis, y_c to the image right, z_c to the image bottom, so the pinhole model
of the text, ``[y_c/x_c, z_c/x_c] = [u/f, v/f]``, holds with ``(u, v)`` measured from the
principal point. The relative position in {I} is ``p = p_target - p_uav = [p_x, p_y, -h]``
(the text lost the minus: z is up and the target is below). Inverting (2.3) for the two
horizontal components is (2.4): the LOS ray through the pixel meets the plane ``z = -h``.

Values (Section 2.6, zeros lost in the text as "h = 5m, rho_d = 3m, V_g = 3m/s,
rho(0) = 11m, V_t = 1m/s"): the guidance loop depends only on the ratios
V_g/rho_d (orbit rate), V_t/V_g, rho(0)/rho_d and h/rho_d, so the text's digits admit
(3 m/s, 30 m, 110 m, 50 m, 1 m/s) or the same scaled by ten. Both give an orbit rate of
0.1 rad/s, rho(0)/rho_d = 11/3 (the "12 1" ticks of Fig. 2.4b, i.e. 1200/1000 or 120/100,
only fit a start above rho_d) and a camera depression of 59 deg on the orbit and 24 deg
at the start. We take the scale of the thesis's airframe, a RASCAL fixed-wing UAV that
cannot fly at 3 m/s: **V_g = 30 m/s, rho_d = 300 m, h = 500 m, rho(0) = 1100 m,
V_t = 10 m/s** (a car; V_t < V_g keeps m(t) of (2.24) positive). The 30 m/s orbit at
300 m needs a 17 deg bank; 30 m/s at 30 m would need 72 deg. ``h = 50 m`` at
``rho_d = 300 m`` is rejected: the target would sit 9.5 deg (2.6 deg at the start)
below the horizon, where (2.4) turns a pixel of noise into tens of metres.
The camera values (focal length, image size, 1 px noise) are not in the text; they are
illustrative.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from fleet.control.unicycle import wrap

# --------------------------------------------------------------------- Section 2.6 values
ALTITUDE_M = 500.0  # h, text "5m"
INITIAL_RANGE_M = 1100.0  # rho(0), text "11m"
TARGET_SPEED_MPS = 10.0  # V_t of the constant-velocity case, text "1m/s"
GRAVITY_MPS2 = 9.80665

# ENU (x east, y north, z up) -> NED coordinates
_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class UAVParams:
    """Level flight at ``altitude_m`` above the target; optional turn-rate saturation."""

    altitude_m: float = ALTITUDE_M
    turn_rate_limit_radps: float = math.inf


@dataclass(frozen=True)
class UAVState:
    """Ground position (x east, y north) and heading from north, clockwise (2.1).

    Also used for the target, with its own speed and heading ``psi_t``.
    """

    x_m: float
    y_m: float
    psi_rad: float


@dataclass(frozen=True)
class RelativeState:
    """Range ``rho``, relative angle ``eta`` and LOS heading (phase) ``theta`` of Section 2.2."""

    range_m: float
    eta_rad: float
    theta_rad: float


@dataclass(frozen=True)
class TargetFrameState:
    """Relative kinematics in the frame {T} fixed on the target, (2.19)-(2.20).

    ``rel_speed_mps`` and ``rel_heading_rad`` are the magnitude and heading of
    ``V_r = V_g - V_t``; ``eta_r_rad`` is the angle from ``lambda_p`` to ``V_r``.
    """

    range_m: float
    eta_r_rad: float
    theta_rad: float
    rel_speed_mps: float
    rel_heading_rad: float


# ----------------------------------------------------------------------------- kinematics


def velocity(speed_mps: float, heading_rad: float) -> tuple[float, float]:
    """Ground velocity (east, north) of (2.1a)-(2.1b)."""
    return speed_mps * math.sin(heading_rad), speed_mps * math.cos(heading_rad)


def step(state: UAVState, omega_radps: float, speed_mps: float, params: UAVParams, dt_s: float) -> UAVState:
    """Exact solution of (2.1) over ``dt_s`` for turn rate and speed held over the step.

    The turn rate is clipped to ``params.turn_rate_limit_radps`` first.
    """
    lim = params.turn_rate_limit_radps
    w = min(max(omega_radps, -lim), lim)
    dpsi = w * dt_s
    psi0 = state.psi_rad
    if abs(dpsi) < 1e-9:
        c = speed_mps * dt_s * (1.0 - dpsi * dpsi / 24.0)  # chord of the arc
        mid = psi0 + 0.5 * dpsi
        return UAVState(state.x_m + c * math.sin(mid), state.y_m + c * math.cos(mid), wrap(psi0 + dpsi))
    r = speed_mps / w
    psi1 = psi0 + dpsi
    return UAVState(
        state.x_m + r * (math.cos(psi0) - math.cos(psi1)),  # integral of V sin psi     (2.1a)
        state.y_m + r * (math.sin(psi1) - math.sin(psi0)),  # integral of V cos psi     (2.1b)
        wrap(psi1),  # (2.1c)
    )


def relative_state(uav: UAVState, target_x_m: float, target_y_m: float) -> RelativeState:
    """``rho``, ``eta`` and ``theta`` from the UAV pose and the target's ground position."""
    dx, dy = target_x_m - uav.x_m, target_y_m - uav.y_m
    theta = math.atan2(dx, dy)  # heading of the LOS, from north clockwise
    return RelativeState(math.hypot(dx, dy), wrap(uav.psi_rad - theta + 0.5 * math.pi), theta)


def relative_rates(
    rel: RelativeState,
    psi_rad: float,
    omega_radps: float,
    speed_mps: float,
    target_speed_mps: float = 0.0,
    target_heading_rad: float = 0.0,
) -> tuple[float, float, float]:
    """(eta', rho', theta') of (2.2a), (2.2b) and (2.31c); (2.15) for ``V_t = 0``."""
    a = target_heading_rad - (psi_rad - rel.eta_rad)  # = psi_t - theta + pi/2
    tangential = speed_mps * math.cos(rel.eta_rad) - target_speed_mps * math.cos(a)
    theta_dot = tangential / rel.range_m  # (2.31c)
    rho_dot = -speed_mps * math.sin(rel.eta_rad) + target_speed_mps * math.sin(a)  # (2.2b)
    return omega_radps - theta_dot, rho_dot, theta_dot  # (2.2a)


def target_frame_state(
    uav: UAVState,
    speed_mps: float,
    target_x_m: float,
    target_y_m: float,
    target_vx_mps: float,
    target_vy_mps: float,
) -> TargetFrameState:
    """(rho, eta_r, theta, V_r, psi_r) from the decomposition V_g = V_t + V_r (2.19)."""
    vx, vy = velocity(speed_mps, uav.psi_rad)
    rx, ry = vx - target_vx_mps, vy - target_vy_mps
    psi_r = math.atan2(rx, ry)
    rel = relative_state(UAVState(uav.x_m, uav.y_m, psi_r), target_x_m, target_y_m)
    return TargetFrameState(rel.range_m, rel.eta_rad, rel.theta_rad, math.hypot(rx, ry), psi_r)


def coordinated_roll_rad(speed_mps: float, turn_rate_radps: float) -> float:
    """Bank angle of a coordinated level turn, tan(phi) = V omega / g (for the camera model)."""
    return math.atan(speed_mps * turn_rate_radps / GRAVITY_MPS2)


# --------------------------------------------------------------------------------- camera


@dataclass(frozen=True)
class CameraParams:
    """Pinhole camera: focal length and principal point in pixels, image size, pixel noise."""

    focal_length_px: float = 1000.0
    cu_px: float = 640.0
    cv_px: float = 360.0
    width_px: int = 1280
    height_px: int = 720
    noise_std_px: float = 1.0


@dataclass(frozen=True)
class Attitude:
    """UAV Euler angles (ZYX from north-east-down): roll, pitch, yaw (yaw = psi in level flight)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True)
class Gimbal:
    """Camera pan (about body z, down) and tilt (about the panned y); tilt -pi/2 looks down."""

    pan_rad: float
    tilt_rad: float


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


@functools.lru_cache(maxsize=64)
def inertial_to_body(att: Attitude) -> np.ndarray:
    """B_I R: coordinates in {I} (east, north, up) to {B} (forward, right, down).

    Cached (read-only): a frame's attitude serves its gimbal, its projection and its (2.4)."""
    r = _rx(att.roll_rad) @ _ry(att.pitch_rad) @ _rz(att.yaw_rad) @ _ENU_TO_NED
    r.setflags(write=False)
    return r


@functools.lru_cache(maxsize=64)
def body_to_camera(g: Gimbal) -> np.ndarray:
    """C_B R: coordinates in {B} to {C} (optical axis, image right, image down); cached, read-only."""
    r = _ry(g.tilt_rad) @ _rz(g.pan_rad)
    r.setflags(write=False)
    return r


def inertial_to_camera(att: Attitude, g: Gimbal) -> np.ndarray:
    """C_I R = C_B R B_I R of (2.3)."""
    return body_to_camera(g) @ inertial_to_body(att)


def project(
    uav_pos_m: tuple[float, float, float],
    att: Attitude,
    g: Gimbal,
    target_pos_m: tuple[float, float, float],
    cam: CameraParams,
    rng: np.random.Generator | None = None,
) -> tuple[float, float]:
    """Image centroid (u, v) in pixels of the target, (2.3) and the pinhole model.

    Gaussian noise of ``cam.noise_std_px`` per axis is added when ``rng`` is given.
    Raises ``ValueError`` if the target is behind the camera.
    """
    p = np.asarray(target_pos_m, dtype=float) - np.asarray(uav_pos_m, dtype=float)
    xc, yc, zc = inertial_to_camera(att, g) @ p  # (2.3)
    if xc <= 0.0:
        raise ValueError("target is behind the camera")
    u = cam.cu_px + cam.focal_length_px * yc / xc
    v = cam.cv_px + cam.focal_length_px * zc / xc
    if rng is not None and cam.noise_std_px > 0.0:
        du, dv = rng.normal(0.0, cam.noise_std_px, 2)
        u, v = u + du, v + dv
    return float(u), float(v)


def in_view(u_px: float, v_px: float, cam: CameraParams) -> bool:
    """Whether a centroid lies inside the image."""
    return 0.0 <= u_px <= cam.width_px and 0.0 <= v_px <= cam.height_px


def locate_target(
    u_px: float,
    v_px: float,
    uav_x_m: float,
    uav_y_m: float,
    altitude_m: float,
    att: Attitude,
    g: Gimbal,
    cam: CameraParams,
) -> tuple[float, float]:
    """Target ground position from centroid, attitude, gimbal, GPS and altitude, (2.4).

    ``[p_x/x_c, p_y/x_c, -h/x_c] = (C_B R B_I R)^-1 [1, u/f, v/f]``: the third row gives
    ``x_c``, the first two the horizontal offset; ``p_target = p_uav + p``.
    Raises ``ValueError`` if the ray does not point below the horizon.
    """
    f = cam.focal_length_px
    ray_c = np.array([1.0, (u_px - cam.cu_px) / f, (v_px - cam.cv_px) / f])
    d = inertial_to_camera(att, g).T @ ray_c  # rotation: inverse = transpose   (2.4)
    if d[2] >= 0.0:
        raise ValueError("line of sight does not meet the ground")
    xc = -altitude_m / d[2]
    return float(uav_x_m + xc * d[0]), float(uav_y_m + xc * d[1])


def point_gimbal(uav_pos_m: tuple[float, float, float], att: Attitude, target_pos_m: tuple[float, float, float]) -> Gimbal:
    """Pan and tilt that put ``target_pos_m`` on the optical axis (an ideal gimbal loop)."""
    p = np.asarray(target_pos_m, dtype=float) - np.asarray(uav_pos_m, dtype=float)
    xb, yb, zb = inertial_to_body(att) @ p
    return Gimbal(math.atan2(yb, xb), -math.atan2(zb, math.hypot(xb, yb)))
