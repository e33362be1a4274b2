"""World and camera frames shared by the sim host, the agents and the mapping code.

Conventions (one place, used everywhere):

* World frame: metres, z up, the floor at z = 0, x / y on the floor plan.
* Robot pose: ``(x, y, yaw)`` with yaw in radians, counter-clockwise from +x.
* Camera frame: OpenCV (x right, y down, z forward). ``camera_to_world`` gives the 4x4
  matrix mapping camera-frame points to world points; ``tilt_deg`` < 0 looks down.
* Depth images hold z-depth in metres along the camera's optical axis (not ray length),
  ``0`` where nothing was hit within range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Pose2D:
    """A robot's planar pose in the world frame."""

    x: float
    y: float
    yaw: float

    def position(self) -> tuple[float, float]:
        return (self.x, self.y)


def intrinsics(width: int, height: int, hfov_deg: float) -> FloatArray:
    """Pinhole intrinsics K (3x3) with square pixels and the principal point at the centre."""
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    if not 0.0 < hfov_deg < 180.0:
        raise ValueError(f"hfov must be in (0, 180) degrees, got {hfov_deg}")
    focal = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return np.array([[focal, 0.0, (width - 1) / 2.0], [0.0, focal, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def camera_to_world(pose: Pose2D, height_m: float, tilt_deg: float) -> FloatArray:
    """4x4 transform from the camera frame (OpenCV) to the world frame.

    The camera sits ``height_m`` above the robot's floor position, looks along the robot's
    heading and is pitched by ``tilt_deg`` (negative: down).
    """
    cy, sy = math.cos(pose.yaw), math.sin(pose.yaw)
    forward = np.array([cy, sy, 0.0])
    left = np.array([-sy, cy, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    tilt = math.radians(tilt_deg)
    z_cam = math.cos(tilt) * forward + math.sin(tilt) * up
    y_cam = -(math.cos(tilt) * up - math.sin(tilt) * forward)
    x_cam = -left
    transform = np.eye(4)
    transform[:3, 0] = x_cam
    transform[:3, 1] = y_cam
    transform[:3, 2] = z_cam
    transform[:3, 3] = [pose.x, pose.y, height_m]
    return transform


def world_to_camera(pose: Pose2D, height_m: float, tilt_deg: float) -> FloatArray:
    """Inverse of :func:`camera_to_world` (the "extrinsic" matrix open3d expects)."""
    c2w = camera_to_world(pose, height_m, tilt_deg)
    w2c = np.eye(4)
    rot = c2w[:3, :3]
    w2c[:3, :3] = rot.T
    w2c[:3, 3] = -rot.T @ c2w[:3, 3]
    return w2c


def backproject(depth: NDArray[np.float32], k: FloatArray, c2w: FloatArray) -> FloatArray:
    """World points (N x 3) of every pixel with a positive depth."""
    rows, cols = np.nonzero(depth > 0)
    z = depth[rows, cols].astype(np.float64)
    x = (cols - k[0, 2]) * z / k[0, 0]
    y = (rows - k[1, 2]) * z / k[1, 1]
    cam = np.stack([x, y, z, np.ones_like(z)], axis=0)
    points: FloatArray = (c2w @ cam)[:3].T
    return points


def wrap_angle(angle: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    wrapped = math.atan2(math.sin(angle), math.cos(angle))
    return wrapped if wrapped != -math.pi else math.pi
