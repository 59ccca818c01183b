"""Scores of a hand fit against the ground truth of a synthetic capture.

- Keypoint error (px): ``|π(fit keypoint) − u_gt|`` per frame and keypoint, with ``u_gt`` the true projections
  of the rendered hand at the frames' ``source_indices`` (all 21, hidden ones included: the fit predicts them).
- Camera error: the fitted and true canonical frames agree only up to a similarity (the fitted hand's size
  trades against its distance, and its canonical frame may sit slightly elsewhere), so the fitted camera
  centres ``C_t = −R_tᵀ T_t`` are first aligned to the true ones by the least-squares similarity
  ``C_gt ≈ s·A·C + b`` (Umeyama 1991, no reflection). Then rotation error ``∠(R_gt,t ᵀ · R_t Aᵀ)`` (°) and
  translation error ``|C_gt,t − (s·A·C_t + b)|`` (mm).
- Surface misfit (px, :func:`surface_misfit`): how far the cameras disagree with each other about a rigid object,
  which is what a reconstruction from them sees and the two errors above do not tell apart from a harmless common
  motion: points of the true surface, projected by the true cameras and by the fitted ones once those are moved by
  the similarity that best reconciles the two (0 for any similarity of the true cameras).
- The camera errors are given twice: over every frame (the cameras the tracking stage writes, interpolated ones
  included) and, with the alignment fitted again, over the observed frames only (``*_observed``: a hand was
  detected and the frame kept; the frames NeuS trains on, see :mod:`hhor.neus.data`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from hhor.camera import project, world_to_camera
from hhor.capture.groundtruth import GT_FILE, at_frames, load_ground_truth
from hhor.eval.geometry import kabsch_umeyama, sample_points


def camera_centres(w2c: np.ndarray) -> np.ndarray:
    """(N, 4, 4) world -> camera to camera centres (N, 3) in the world frame, ``−Rᵀ T``."""
    return -np.einsum("nji,nj->ni", w2c[:, :3, :3], w2c[:, :3, 3])


def camera_errors(w2c: np.ndarray, w2c_gt: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Per-frame rotation error (°) and centre error (mm) after the similarity alignment; also the scale s."""
    if w2c.shape != w2c_gt.shape or w2c.shape[1:] != (4, 4):
        raise ValueError(f"camera arrays must both be (N, 4, 4), got {w2c.shape} and {w2c_gt.shape}")
    c, c_gt = camera_centres(w2c), camera_centres(w2c_gt)
    A, b, s = kabsch_umeyama(c, c_gt, scale=True)
    R_aligned = w2c[:, :3, :3] @ A.T
    rot = Rotation.from_matrix(np.einsum("nji,njk->nik", w2c_gt[:, :3, :3], R_aligned)).magnitude()
    trans = np.linalg.norm(c_gt - (c @ (s * A).T + b), axis=1)
    return np.degrees(rot), 1000.0 * trans, s


def _project(w2c: np.ndarray, K: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 4, 4) cameras, (P, 3) points -> (N, P, 2) pixels (depths clamped at 1e-6: a point behind a camera lands far)."""
    x = np.einsum("nij,pj->npi", w2c[:, :3, :3], points) + w2c[:, None, :3, 3]
    x[..., 2] = np.maximum(x[..., 2], 1e-6)
    return project(x, K)


def surface_misfit(w2c: np.ndarray, w2c_gt: np.ndarray, K: np.ndarray, points: np.ndarray, scale_px: float = 5.0) -> np.ndarray:
    """Per-frame median image distance (N,) px between ``points`` (P, 3; true world frame, e.g. samples of the true
    surface) projected by the true cameras ``w2c_gt`` and by the cameras ``w2c`` (N, 4, 4) in their own world,
    after mapping the points into it by the similarity ``x ↦ s·A·x + b`` that minimises the distances (robust least
    squares, Cauchy loss of scale ``scale_px``, started from the inverse of :func:`camera_errors`' alignment)."""
    if w2c.shape != w2c_gt.shape or w2c.shape[1:] != (4, 4) or len(w2c) < 3:
        raise ValueError(f"camera arrays must both be (N ≥ 3, 4, 4), got {w2c.shape} and {w2c_gt.shape}")
    uv_gt = _project(w2c_gt, K, points)
    A, b, s = kabsch_umeyama(camera_centres(w2c), camera_centres(w2c_gt), scale=True)  # C_gt ≈ s·A·C + b

    def moved(p):  # the points in w2c's world under the similarity p = (rotation vector, translation, log scale)
        return np.exp(p[6]) * points @ Rotation.from_rotvec(p[:3]).as_matrix().T + p[3:6]

    start = np.r_[Rotation.from_matrix(A.T).as_rotvec(), -A.T @ b / s, -np.log(s)]
    fit = least_squares(lambda p: (_project(w2c, K, moved(p)) - uv_gt).ravel(), start, loss="cauchy", f_scale=scale_px)
    return np.median(np.linalg.norm(_project(w2c, K, moved(fit.x)) - uv_gt, axis=-1), axis=1)


def keypoint_errors(uv: np.ndarray, uv_gt: np.ndarray) -> np.ndarray:
    """(N, 21) pixel distances between fitted and true 2D keypoints, both (N, 21, 2)."""
    if uv.shape != uv_gt.shape:
        raise ValueError(f"keypoint arrays differ in shape: {uv.shape} vs {uv_gt.shape}")
    return np.linalg.norm(uv - uv_gt, axis=-1)


def hand_metrics(keypoints_2d: np.ndarray, w2c: np.ndarray, gt_keypoints_2d: np.ndarray, gt_w2c: np.ndarray,
                 gt_visible: np.ndarray, observed: np.ndarray | None = None, K: np.ndarray | None = None,
                 surface_points: np.ndarray | None = None) -> dict:
    """Summary of the scores above (medians and means over frames and keypoints), JSON-ready; ``observed`` (N,)
    bool marks the tracked frames (None: all). With the fitted cameras' intrinsics ``K`` (3, 3; the true cameras
    are projected with them too, so a focal guess that differs from the truth counts in the misfit, as it does in
    a reconstruction) and ``surface_points`` (P, 3) of the true object, also the median and the mean surface misfit
    over the observed frames (px)."""
    kp = keypoint_errors(keypoints_2d, gt_keypoints_2d)
    rot, trans, scale = camera_errors(w2c, gt_w2c)
    observed = np.ones(len(w2c), bool) if observed is None else np.asarray(observed, bool)
    rot_obs = trans_obs = misfit_obs = np.array([np.nan])  # a similarity alignment needs 3 cameras
    if observed.sum() >= 3:
        rot_obs, trans_obs, _ = camera_errors(w2c[observed], gt_w2c[observed])
        if K is not None and surface_points is not None:
            misfit_obs = surface_misfit(w2c[observed], gt_w2c[observed], K, surface_points)
    return {
        "keypoint_error_px_median": float(np.median(kp)),
        "keypoint_error_px_mean": float(kp.mean()),
        "keypoint_error_visible_px_median": float(np.median(kp[gt_visible])) if gt_visible.any() else None,
        "rotation_error_deg_median": float(np.median(rot)),
        "rotation_error_deg_mean": float(rot.mean()),
        "rotation_error_deg_max": float(rot.max()),
        "translation_error_mm_median": float(np.median(trans)),
        "translation_error_mm_mean": float(trans.mean()),
        "alignment_scale": scale,
        "observed_fraction": float(observed.mean()),
        "rotation_error_deg_median_observed": float(np.median(rot_obs)),
        "rotation_error_deg_max_observed": float(np.max(rot_obs)),  # the worst camera NeuS trains on
        "translation_error_mm_median_observed": float(np.median(trans_obs)),
        "surface_misfit_px_median_observed": float(np.median(misfit_obs)),
        "surface_misfit_px_mean_observed": float(np.mean(misfit_obs)),  # a few bad frames show here, not in the median
        "keypoint_error_px_median_observed": float(np.median(kp[observed])) if observed.any() else None,
    }


def score_fit(fit_path: str | Path, frames_dir: str | Path, capture_npz: str | Path, gt_mesh: str | Path | None = None,
              surface_samples: int = 300) -> dict:
    """:func:`hand_metrics` of a ``fit.npz`` (rule ``fit_hand``) against a synthetic capture's ``gt/capture.npz``,
    at the frames of ``frames_dir`` (their ``source_indices`` in the 30 fps video, images resized by its ``scale``);
    the surface misfit over ``surface_samples`` points of ``gt_mesh`` (the object at its grasp pose, hand frame)
    when given."""
    capture_npz = Path(capture_npz)
    if capture_npz.parts[-2:] != GT_FILE.parts:
        raise ValueError(f"{capture_npz} is not a capture's {GT_FILE}")
    meta = json.loads((Path(frames_dir) / "frames.json").read_text())
    gt = at_frames(load_ground_truth(capture_npz.parents[1]), meta["source_indices"], str(capture_npz))
    with np.load(fit_path) as fit:
        w2c = world_to_camera(fit["R"], fit["T"])
        keypoints_2d, observed, K = fit["keypoints_2d"], fit["observed"].astype(bool), fit["K"]
    if len(w2c) != len(gt["w2c"]):
        raise ValueError(f"{fit_path} has {len(w2c)} frames, {frames_dir} {len(gt['w2c'])}")
    points = sample_points(trimesh.load(gt_mesh, process=False), surface_samples) if gt_mesh is not None else None
    scale = float(meta.get("scale", 1.0))
    return hand_metrics(keypoints_2d, w2c, gt["keypoints_2d"] * scale, gt["w2c"], gt["keypoints_visible"], observed, K, points)
