"""Reading the ground truth of a synthetic capture (``<capture_dir>/gt/capture.npz``, format in
:mod:`hhor.capture.synthesize`). A capture is synthetic exactly when that file exists."""

from __future__ import annotations

from pathlib import Path

import numpy as np

GT_FILE = Path("gt") / "capture.npz"
SEMANTIC_FILE = Path("gt") / "semantic.npz"
_REQUIRED = ("K", "w2c", "hand_pose", "hand_betas", "keypoints_2d", "keypoints_3d", "keypoints_visible")
PER_FRAME = ("w2c", "hand_R", "hand_T", "object_to_hand", "keypoints_2d", "keypoints_3d", "keypoints_visible", "times_s")


def has_ground_truth(capture_dir: str | Path | None) -> bool:
    """Whether ``capture_dir`` holds a synthetic capture's ground truth."""
    return capture_dir is not None and (Path(capture_dir) / GT_FILE).is_file()


def load_ground_truth(capture_dir: str | Path) -> dict[str, np.ndarray]:
    """All arrays of ``gt/capture.npz`` (per video frame, 30 fps); a missing file or key raises naming it."""
    path = Path(capture_dir) / GT_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: ground truth exists only for synthetic captures")
    with np.load(path) as data:
        gt = {k: data[k] for k in data.files}
    missing = [k for k in _REQUIRED if k not in gt]
    if missing:
        raise ValueError(f"{path} lacks {', '.join(missing)}")
    return gt


def at_frames(gt: dict[str, np.ndarray], source_indices, where: str = "ground truth") -> dict[str, np.ndarray]:
    """The per-video-frame arrays of ``gt`` picked at the extracted frames' ``source_indices``."""
    idx = np.asarray(source_indices, dtype=int)
    n = len(gt["w2c"])
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"{where}: frame index {idx.max()} outside the {n} frames of the ground truth")
    return {k: (v[idx] if k in PER_FRAME else v) for k, v in gt.items()}


def load_semantic_at_frames(path: str | Path, source_indices) -> np.ndarray:
    """GT labels (N, H, W) uint8 (0 background, 1 hand, 2 object, 3 forearm) of a ``gt/semantic.npz`` at the
    extracted frames' ``source_indices``; a missing file or a frame index past its end raises naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"semantic maps {path} do not exist: ground truth exists only for synthetic captures")
    with np.load(path) as data:
        labels = data["labels"]
    idx = np.asarray(source_indices, int)
    if idx.size and (idx.min() < 0 or idx.max() >= len(labels)):
        raise ValueError(f"{path} has {len(labels)} frames; the extracted frames need index {idx.max()}")
    return labels[idx]
