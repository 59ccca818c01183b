"""Files written by rule ``fit_hand`` (in ``results/<id>/hand/``) from a :class:`hhor.hand.fit.HandFit`.

- ``fit.npz``: every field of HandFit (K, pose, betas, R, T, joints, keypoints, keypoints_2d, vertices, faces,
  observed, reprojection_error) plus ``seconds``.
- ``cameras.npz``: ``K`` (3, 3), ``w2c`` (N, 4, 4) canonical -> camera (OpenCV), ``observed`` (N,) bool (False:
  the camera was interpolated, no hand was detected or the frame was rejected).
- ``cameras_sphere.npz`` (NeuS layout): ``world_mat_i = [[K, 0], [0, 1]] @ w2c_i`` (4, 4) and
  ``scale_mat_i`` (4, 4) mapping the unit sphere onto the bounding sphere of the scene: centre = centre of the
  fitted hand's axis-aligned bounding box, radius = ``margin`` × the largest Euclidean distance of a hand
  vertex from it (margin 1.5 by default leaves room for an object held in the hand); the same for all i. Any other
  cameras NeuS trains on (the oracle's true ones) get theirs from the same fitted hand (:func:`scene_sphere`).
- ``fit.jpg``: the fitted hand mesh drawn over a few frames.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from hhor.hand.fit import HandFit
from hhor.video import write_image
from hhor.viz import image_grid


def bounding_sphere(vertices: np.ndarray, margin: float = 1.5) -> tuple[np.ndarray, float]:
    """Centre (3,) of the bbox of ``vertices`` (V, 3) and radius ``margin * max |v − centre|``."""
    if margin <= 0:
        raise ValueError(f"sphere margin must be positive, got {margin}")
    centre = (vertices.min(0) + vertices.max(0)) / 2
    return centre, float(margin * np.linalg.norm(vertices - centre, axis=1).max())


def scene_sphere(vertices: np.ndarray, fit_w2c: np.ndarray, w2c: np.ndarray, observed: np.ndarray,
                 margin: float = 1.5) -> tuple[np.ndarray, float]:
    """The NeuS bounding sphere for cameras ``w2c`` (N, 4, 4), built the same way whichever cameras NeuS uses:
    :func:`bounding_sphere` of the fitted hand (canonical vertices (V, 3)) as those cameras place it, i.e. of
    ``c2w_t · fit_w2c_t · v`` over the ``observed`` (N,) frames of the fit (``fit_w2c`` (N, 4, 4)). For the tracked
    cameras themselves (``w2c = fit_w2c``) that is the fitted hand's own sphere."""
    use = np.asarray(observed, bool)
    if not use.any():
        raise ValueError("no observed frame to place the fitted hand by")
    placed = np.linalg.inv(w2c[use]) @ fit_w2c[use]  # (M, 4, 4) canonical of the fit -> the cameras' world
    points = np.einsum("mij,vj->mvi", placed[:, :3, :3], vertices) + placed[:, None, :3, 3]
    return bounding_sphere(points.reshape(-1, 3), margin)


def neus_cameras(K: np.ndarray, w2c: np.ndarray, centre: np.ndarray, radius: float) -> dict[str, np.ndarray]:
    """``cameras_sphere.npz`` contents: ``world_mat_i``, ``scale_mat_i`` (4, 4) for i < N (see module docstring)."""
    K4 = np.eye(4)
    K4[:3, :3] = K
    scale = np.diag([radius, radius, radius, 1.0])
    scale[:3, 3] = centre
    out = {}
    for i, m in enumerate(w2c):
        out[f"world_mat_{i}"] = K4 @ m
        out[f"scale_mat_{i}"] = scale
    return out


def draw_mesh(rgb: np.ndarray, vertices_cam: np.ndarray, faces: np.ndarray, K: np.ndarray, alpha: float = 0.55) -> np.ndarray:
    """Blend the shaded mesh (camera frame vertices (V, 3), faces (F, 3)) over ``rgb`` (painter's algorithm)."""
    tri = vertices_cam[faces]  # (F, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-12
    centre = tri.mean(1)
    shade = np.abs((normal * centre).sum(1)) / (np.linalg.norm(centre, axis=1) + 1e-12)
    uv = vertices_cam[:, :2] / np.maximum(vertices_cam[:, 2:3], 1e-3) * np.diag(K)[:2] + K[:2, 2]
    layer, mask = rgb.copy(), np.zeros(rgb.shape[:2], np.uint8)
    for f in np.argsort(-centre[:, 2]):
        if centre[f, 2] <= 0:
            continue
        pts = np.round(uv[faces[f]] * 4).astype(np.int32)  # 2 bits of sub-pixel precision
        color = (np.array([90, 170, 255]) * (0.35 + 0.65 * shade[f])).tolist()
        cv2.fillConvexPoly(layer, pts, color, cv2.LINE_AA, shift=2)
        cv2.fillConvexPoly(mask, pts, 255, shift=2)
    blend = ((1 - alpha) * rgb + alpha * layer).astype(np.uint8)
    return np.where(mask[..., None] > 0, blend, rgb)


def fit_picture(frames: np.ndarray, fit: HandFit, count: int = 8) -> np.ndarray:
    """Contact sheet: the fitted hand over ``count`` frames, captioned with the reprojection error."""
    pick = np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int)
    images, captions = [], []
    for i in pick:
        verts = fit.vertices @ fit.R[i].T + fit.T[i]
        images.append(draw_mesh(frames[i], verts, fit.faces, fit.K))
        captions.append(f"frame {i}: {fit.reprojection_error[i]:.1f} px" if fit.observed[i] else f"frame {i}: interpolated")
    return image_grid(images, captions)


def write_fit(out_dir: str | Path, fit: HandFit, frames: np.ndarray, sphere_margin: float = 1.5) -> None:
    """Write fit.npz, cameras.npz, cameras_sphere.npz and fit.jpg into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fields = {k: v for k, v in vars(fit).items() if isinstance(v, np.ndarray)}
    np.savez_compressed(out_dir / "fit.npz", **fields, seconds=fit.seconds, side=fit.side)
    np.savez_compressed(out_dir / "cameras.npz", K=fit.K, w2c=fit.w2c, observed=fit.observed)
    centre, radius = scene_sphere(fit.vertices, fit.w2c, fit.w2c, fit.observed, sphere_margin)
    np.savez(out_dir / "cameras_sphere.npz", **neus_cameras(fit.K, fit.w2c, centre, radius))
    write_image(out_dir / "fit.jpg", fit_picture(frames, fit))
