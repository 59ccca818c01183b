"""Pinhole cameras in OpenCV convention (x right, y down, z forward).

A camera is an intrinsic matrix ``K`` (3, 3) and a world-to-camera rigid transform ``w2c`` (4, 4):
``x_cam = w2c[:3, :3] @ x_world + w2c[:3, 3]``, ``uv = (K @ x_cam)[:2] / z``.
"""

from __future__ import annotations

import numpy as np


def default_intrinsics(width: int, height: int, focal_factor: float = 1.2) -> np.ndarray:
    """Intrinsics from the image size only, as in HHOR: ``f = 1.2 * min(H, W)``, centred principal point.

    Returns:
        K: (3, 3) float64.
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    f = focal_factor * min(width, height)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a rigid/affine 4x4 transform. ``T`` (4, 4), ``points`` (..., 3) -> (..., 3)."""
    return points @ T[:3, :3].T + T[:3, 3]


def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Project camera-frame points. ``points_cam`` (..., 3) with z > 0 -> pixel coordinates (..., 2)."""
    uvw = points_cam @ K.T
    return uvw[..., :2] / uvw[..., 2:3]


def pixel_rays(K: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Unit ray directions in the camera frame through pixel coordinates ``uv`` (N, 2) -> (N, 3).

    Pixel centres are at integer + 0.5 (pass ``np.indices`` + 0.5 for a full image).
    """
    ones = np.ones((uv.shape[0], 1))
    d = np.concatenate([uv, ones], axis=1) @ np.linalg.inv(K).T
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def world_to_camera(R: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Per-frame rotations (N, 3, 3) and translations (N, 3) -> world-to-camera transforms (N, 4, 4)."""
    out = np.tile(np.eye(4), (len(R), 1, 1))
    out[:, :3, :3], out[:, :3, 3] = R, T
    return out


def rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Stack a rotation (3, 3) and translation (3,) into a 4x4 transform."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T
