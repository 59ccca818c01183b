"""Rule ``fit_hand``: the sequence fit of :mod:`hhor.hand.fit` on a capture's keypoints and frames, written in
the layouts of :mod:`hhor.hand.export`, with the fit's own figures in ``metrics.json``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hhor.config import FitConfig, HandConfig, MasksConfig
from hhor.frames import load_frames
from hhor.hand.export import write_fit
from hhor.hand.fit import fit_intrinsics, fit_sequence, refine_fit
from hhor.hand.keypoints import Keypoints, require_hand
from hhor.hand.model import load_hand_model


def fit_hand(
    keypoints_path: str | Path, frames_dir: str | Path, out_dir: str | Path, cfg: FitConfig = FitConfig(),
    hand_cfg: HandConfig = HandConfig(), min_detected_fraction: float = 0.5, masks_cfg: MasksConfig = MasksConfig(),
) -> dict:  # fmt: skip
    """Rule ``fit_hand``: fit, write the files of :mod:`hhor.hand.export` and ``metrics.json``; returns the metrics.

    ``metrics.json`` holds the fit's own figures (detection rate, reprojection error against the detections,
    observed fraction, time); its scores against a synthetic capture's ground truth are the scoring rule's
    (:func:`hhor.eval.hand.score_fit`).
    """
    frames, bg, meta = load_frames(frames_dir)
    kp = Keypoints.load(keypoints_path)
    n, h, w = frames.shape[:3]
    if len(kp.detected) != n:
        raise ValueError(f"{keypoints_path} has keypoints for {len(kp.detected)} frames but {frames_dir} has {n}")
    if (kp.width, kp.height) != (w, h):
        raise ValueError(f"{keypoints_path} is for {kp.width}x{kp.height} images but {frames_dir} holds {w}x{h}")
    side = hand_cfg.resolve(kp.side, str(keypoints_path))  # auto: the side detect_keypoints decided
    require_hand(kp.detected, str(frames_dir), min_detected_fraction)
    K = fit_intrinsics(w, h, cfg)
    fit = fit_sequence(kp, load_hand_model(hand_cfg.model_path, side), K, cfg)
    features = None
    if cfg.refine_features:
        fit, features = refine_fit(fit, kp, frames, bg, cfg, masks_cfg)
    write_fit(out_dir, fit, frames, cfg.sphere_margin)
    metrics = {
        "frames": n,
        "detection_rate": kp.detection_rate,
        "detector": kp.detector,
        "side": side,
        "observed_fraction": float(np.mean(fit.observed)),
        "reprojection_error_px_median": float(np.nanmedian(fit.reprojection_error)),
        "fit_seconds": fit.seconds,
        "share_hand_params": cfg.share_hand_params,
        "energy": fit.energy,
        "feature_refinement": features,
    }
    (Path(out_dir) / "metrics.json").write_text(json.dumps(metrics, indent=1))
    return metrics
