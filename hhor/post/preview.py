"""Preview pictures of meshes and point sets: orthographic, z-buffered point splats from a few viewpoints.

Each point is drawn as a square of side 2·``radius`` pixels (1 pixel for radius 1); the nearest point wins each
pixel. With normals, colours are shaded by ``0.35 + 0.65·|n·d|`` (d the viewing direction). The views look at the
points' bbox centre from three directions (:data:`VIEWS`) so a person sees the whole shape at a glance.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

# (azimuth, elevation) in degrees of the preview viewpoints.
VIEWS = ((0.0, 15.0), (100.0, 20.0), (200.0, 60.0))


def view_rotations(views=VIEWS) -> np.ndarray:
    """Camera rotations (K, 3, 3) mapping object coordinates to view coordinates (x right, y down, z away)."""
    out = []
    for az, el in views:
        r = Rotation.from_euler("yx", [az, el], degrees=True).as_matrix()  # Rx(el) @ Ry(az)
        out.append(np.diag([1.0, -1.0, -1.0]) @ r)  # object y up, view y down; camera looks along -z_obj
    return np.stack(out)


def splat(points: np.ndarray, colors: np.ndarray, rotation: np.ndarray, centre: np.ndarray, extent: float,
          normals: np.ndarray | None = None, size: int = 256, radius: int = 1,
          background: tuple[int, int, int] = (255, 255, 255)) -> np.ndarray:
    """Render points (N, 3) with colours (N, 3) uint8 seen through ``rotation`` (3, 3) -> (size, size, 3) uint8.

    ``centre`` (3,) maps to the image centre and ``extent`` (same units as the points) spans 90 % of the width.
    """
    img = np.empty((size, size, 3), np.uint8)
    img[:] = background
    if len(points) == 0:
        return img
    p = (np.asarray(points, float) - centre) @ rotation.T
    px = np.round(p[:, :2] / max(extent, 1e-12) * 0.9 * size + size / 2).astype(int)
    col = np.asarray(colors, float)
    if normals is not None:
        n = np.asarray(normals, float) @ rotation.T
        col = col * (0.35 + 0.65 * np.abs(n[:, 2:3]))
    offsets = np.arange(-radius + 1, radius + 1) if radius > 1 else np.zeros(1, int)
    rank = np.empty(len(p), np.int64)
    rank[np.argsort(p[:, 2])] = np.arange(len(p))  # 0 = nearest (smallest view z)
    keys = []
    for dy in offsets:
        for dx in offsets:
            x, y = px[:, 0] + dx, px[:, 1] + dy
            ok = (x >= 0) & (x < size) & (y >= 0) & (y < size)
            keys.append((y[ok] * size + x[ok]) * len(p) + rank[ok])
    key = np.sort(np.concatenate(keys))  # by pixel, then nearest first
    if not len(key):  # every point is outside the picture
        return img
    flat, near = np.divmod(key, len(p))
    first = np.r_[True, flat[1:] != flat[:-1]]
    by_rank = np.argsort(p[:, 2])
    img.reshape(-1, 3)[flat[first]] = np.clip(col[by_rank[near[first]]], 0, 255).astype(np.uint8)
    return img


def views_of(points: np.ndarray, colors: np.ndarray, normals: np.ndarray | None = None, size: int = 256,
             centre: np.ndarray | None = None, extent: float | None = None, radius: int = 2) -> list[np.ndarray]:
    """:func:`splat` of the same points from each of :data:`VIEWS` (shared centre and extent) -> list of images."""
    points = np.asarray(points, float)
    if centre is None:
        centre = 0.5 * (points.min(0) + points.max(0)) if len(points) else np.zeros(3)
    if extent is None:
        extent = float(np.linalg.norm(points.max(0) - points.min(0))) if len(points) else 1.0
    return [splat(points, colors, r, centre, extent, normals, size, radius) for r in view_rotations()]


def distance_colors(d: np.ndarray, d_max: float) -> np.ndarray:
    """Colour map of distances (N,) clipped to [0, d_max] (blue small -> red large, OpenCV JET) -> (N, 3) uint8 RGB."""
    v = np.clip(np.asarray(d, float) / max(d_max, 1e-12), 0, 1)
    bgr = cv2.applyColorMap((v * 255).astype(np.uint8).reshape(-1, 1), cv2.COLORMAP_JET).reshape(-1, 3)
    return bgr[:, ::-1].copy()
