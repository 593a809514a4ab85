"""The layout of a robot's observation (SPEC §1), shared by the engine, the faces and controllers.

Observation per robot: float32 vector of 22 = 8 proximity, 8 light, 3 ground (after the 5-step
window: 0 black, 0.5 grey, 1 white), the neighbour count n, the attraction vector (x, y) in the
robot's frame. Action per robot: (left, right) wheel velocities as fractions of ``MAX_SPEED``.
"""

import numpy as np

OBS_SIZE = 22
PROXIMITY = slice(0, 8)
LIGHT = slice(8, 16)
GROUND = slice(16, 19)
NEIGHBOURS = 19
ATTRACTION = slice(20, 22)

MAX_SPEED = 0.12  # m/s, one wheel
WHEEL_DISTANCE = 0.053  # m
ROBOT_RADIUS = 0.035  # m
CONTROL_DT = 0.1  # s

# Where proximity and light readings are reported (radians, 0 = ahead, counter-clockwise).
SENSOR_ANGLES = np.radians([17.0, 50.0, 90.0, 150.0, 210.0, 270.0, 310.0, 343.0])
SENSOR_DIRECTIONS = np.stack([np.cos(SENSOR_ANGLES), np.sin(SENSOR_ANGLES)], -1)  # (8, 2)


def aggregate(readings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vector sum of 8 (reading, sensor angle) pairs: readings (..., 8) -> (length, angle) each (...)."""
    v = readings @ SENSOR_DIRECTIONS
    return np.hypot(v[..., 0], v[..., 1]), np.arctan2(v[..., 1], v[..., 0])
