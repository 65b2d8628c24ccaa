"""The seeded random streams of a run, in one table.

Every random draw of a run comes from a stream named here, keyed by the run's seed (and,
where it says so, a robot or camera id), so that each draw depends only on what it is for:
adding a robot or a camera does not change the others' draws, and two processes that draw
the same thing get the same numbers. The values are arbitrary but fixed: changing one
changes every trajectory of that stream (``trajectory_sha256``).

numpy streams (``np.random.default_rng([seed, ..., STREAM, ...])``):

==================  =====================================================  =================
stream              draws                                                  key
==================  =====================================================  =================
``INITIAL_POSES``   the robots' start poses (rejection sampling)           seed
``PLANT``           one robot's channel parameters and disturbance phases  seed, robot id
``ODOMETRY``        one robot's odometry scale and bias errors             seed, robot id
``CAMERA_NOISE``    one camera's pixel noise, dropouts and mix-ups         seed, camera id
``CALIBRATION``     one camera's calibration residuals                     seed, camera id
``AGENT_START``     the Chapter 3 agents' start positions and velocities   seed
``TARGET_NOISE``    the target's process noise (3.2)                       seed
``TARGET_FIX``      one agent's measurements of the target (3.3)           seed, robot id
``UAV_START``       the Chapter 2 UAVs' start ranges, bearings, headings   seed
``UAV_CAMERA``      one UAV camera's centroid noise (2.3)                  seed, robot id
==================  =====================================================  =================

Counter-based streams of the radio (:func:`fleet.sim.radio.uniform`, a hash of seed,
stream, link and message sequence number): ``RADIO_LOSS`` and ``RADIO_JITTER``.
"""

from __future__ import annotations

import numpy as np

INITIAL_POSES = 0x5EED
PLANT = 0x91A47
ODOMETRY = 0x0D0E7
CAMERA_NOISE = 0xCA3E7A
CALIBRATION = 0xCA1B
AGENT_START = 0xA9E27
TARGET_NOISE = 0x7A29E7
TARGET_FIX = 0x7F1C
UAV_START = 0x0A757
UAV_CAMERA = 0x0AC4
RADIO_LOSS = 1
RADIO_JITTER = 3


def initial_poses(seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, INITIAL_POSES])


def plant(seed: int, robot_id: int) -> np.random.Generator:
    return np.random.default_rng([seed, robot_id, PLANT])


def odometry(seed: int, robot_id: int) -> np.random.Generator:
    return np.random.default_rng([seed, robot_id, ODOMETRY])


def camera_noise(seed: int, camera_id: int) -> np.random.Generator:
    return np.random.default_rng([seed, CAMERA_NOISE, camera_id])


def calibration(seed: int, camera_id: int) -> np.random.Generator:
    return np.random.default_rng([seed, CALIBRATION, camera_id])


def agent_start(seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, AGENT_START])


def target_noise(seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, TARGET_NOISE])


def target_fix(seed: int, robot_id: int) -> np.random.Generator:
    return np.random.default_rng([seed, TARGET_FIX, robot_id])


def uav_start(seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, UAV_START])


def uav_camera(seed: int, robot_id: int) -> np.random.Generator:
    return np.random.default_rng([seed, UAV_CAMERA, robot_id])
