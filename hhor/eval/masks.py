"""Intersection over union of semantic maps against the ground truth.

``IoU(A, B) = |A ∩ B| / |A ∪ B|`` over all pixels of all frames pooled (1.0 when both are empty).

- *foreground IoU*: the estimated foreground before the forearm cut versus GT labels {hand, object, forearm};
- *class IoU* for hand (1), object (2) and background (0): estimated label == c versus GT label == c, where
  the forearm (3, in both) counts as background.
"""

from __future__ import annotations

import numpy as np

from hhor.labels import BACKGROUND, FOREARM, HAND, OBJECT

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
