"""Scores of a hand fit against the ground truth of a synthetic capture.

- Keypoint error (px): ``|π(fit keypoint) − u_gt|`` per frame and keypoint, with ``u_gt`` the true projections
  of the rendered hand at the frames' ``source_indices`` (all 21, hidden ones included: the fit predicts them).
- Camera error: the fitted and true canonical frames agree only up to a similarity (the fitted hand's size
  trades against its distance, and its canonical frame may sit slightly elsewhere), so the fitted camera
  centres ``C_t = −R_tᵀ T_t`` are first aligned to the true ones by the least-squares similarity
  ``C_gt ≈ s·A·C + b`` (Umeyama 1991, no reflection). Then rotation error ``∠(R_gt,t ᵀ · R_t Aᵀ)`` (°) and
  translation error ``|C_gt,t − (s·A·C_t + b)|`` (mm).
- The camera errors are given twice: over every frame (the cameras the tracking stage writes, interpolated ones
  included) and, with the alignment fitted again, over the observed frames only (``*_observed``: a hand was
  detected and the frame kept; the frames NeuS trains on, see :mod:`hhor.neus.data`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hhor.eval.geometry import kabsch_umeyama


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


def keypoint_errors(uv: np.ndarray, uv_gt: np.ndarray) -> np.ndarray:
    """(N, 21) pixel distances between fitted and true 2D keypoints, both (N, 21, 2)."""
    if uv.shape != uv_gt.shape:
        raise ValueError(f"keypoint arrays differ in shape: {uv.shape} vs {uv_gt.shape}")
    return np.linalg.norm(uv - uv_gt, axis=-1)


def hand_metrics(keypoints_2d: np.ndarray, w2c: np.ndarray, gt_keypoints_2d: np.ndarray, gt_w2c: np.ndarray,
                 gt_visible: np.ndarray, observed: np.ndarray | None = None) -> dict:
    """Summary of the scores above (medians and means over frames and keypoints), JSON-ready; ``observed`` (N,)
    bool marks the tracked frames (None: all)."""
    kp = keypoint_errors(keypoints_2d, gt_keypoints_2d)
    rot, trans, scale = camera_errors(w2c, gt_w2c)
    observed = np.ones(len(w2c), bool) if observed is None else np.asarray(observed, bool)
    rot_obs = trans_obs = np.array([np.nan])  # a similarity alignment needs 3 cameras
    if observed.sum() >= 3:
        rot_obs, trans_obs, _ = camera_errors(w2c[observed], gt_w2c[observed])
    return {
        "keypoint_error_px_median": float(np.median(kp)),
        "keypoint_error_px_mean": float(kp.mean()),
        "keypoint_error_visible_px_median": float(np.median(kp[gt_visible])) if gt_visible.any() else None,
        "rotation_error_deg_median": float(np.median(rot)),
        "rotation_error_deg_mean": float(rot.mean()),
        "translation_error_mm_median": float(np.median(trans)),
        "translation_error_mm_mean": float(trans.mean()),
        "alignment_scale": scale,
        "observed_fraction": float(observed.mean()),
        "rotation_error_deg_median_observed": float(np.median(rot_obs)),
        "translation_error_mm_median_observed": float(np.median(trans_obs)),
        "keypoint_error_px_median_observed": float(np.median(kp[observed])) if observed.any() else None,
    }
