"""Intersection over union of semantic maps against the ground truth.

``IoU(A, B) = |A ∩ B| / |A ∪ B|`` over all pixels of all frames pooled (1.0 when both are empty).

- *foreground IoU*: the estimated foreground before the forearm cut versus GT labels {hand, object, forearm}; scored
  from the maps on disk (:func:`score_masks`) that foreground is their labels {hand, object, forearm}, what NeuS
  takes for not empty;
- *class IoU* for hand (1), object (2) and background (0): estimated label == c versus GT label == c, where
  the forearm (3, in both) counts as background.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hhor.capture.groundtruth import load_semantic_at_frames
from hhor.labels import BACKGROUND, FOREARM, HAND, OBJECT
from hhor.masks.io import load_labels

CLASSES = {"background": BACKGROUND, "hand": HAND, "object": OBJECT}


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Pooled IoU of two boolean arrays of the same shape."""
    if a.shape != b.shape:
        raise ValueError(f"IoU of arrays of different shapes {a.shape} and {b.shape}")
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


def mask_ious(labels: np.ndarray, foreground: np.ndarray, gt_labels: np.ndarray) -> dict[str, float]:
    """IoUs (module docstring) of ``labels`` (N, H, W) 0-3 and ``foreground`` (N, H, W) bool vs GT (N, H, W) 0-3."""
    gt = np.where(gt_labels == FOREARM, BACKGROUND, gt_labels)
    labels = np.where(labels == FOREARM, BACKGROUND, labels)
    out = {"foreground": iou(foreground, gt_labels > 0)}
    out.update({name: iou(labels == c, gt == c) for name, c in CLASSES.items()})
    return out


def score_masks(masks_dir: str | Path, frames_dir: str | Path, semantic: str | Path, fit_path: str | Path | None = None) -> dict:
    """IoUs of a ``make_masks`` output directory against a synthetic capture's ``semantic`` maps (``gt/semantic.npz``)
    at the frames of ``frames_dir``, over all frames and, under ``observed``, over the frames with a tracked hand in
    the ``fit.npz`` at ``fit_path`` (the frames NeuS trains on, :mod:`hhor.neus.data`)."""
    meta = json.loads((Path(frames_dir) / "frames.json").read_text())
    labels = load_labels(masks_dir)
    gt = load_semantic_at_frames(semantic, meta["source_indices"])
    if labels.shape != gt.shape:
        raise ValueError(f"maps of {masks_dir} have shape {labels.shape}, the ground truth {semantic} {gt.shape}")
    scores = mask_ious(labels, labels != BACKGROUND, gt)
    if fit_path is not None:
        with np.load(fit_path) as fit:
            observed = fit["observed"].astype(bool)
        if observed.any():
            scores["observed"] = {"frames": int(observed.sum()), **mask_ious(labels[observed], labels[observed] != BACKGROUND, gt[observed])}
    return scores
