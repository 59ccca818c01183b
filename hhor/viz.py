"""Small pictures a person can look at: image grids with captions, keypoint and mask overlays."""

from __future__ import annotations

import cv2
import numpy as np

# Semantic label colours (RGB): 0 background, 1 hand, 2 object, 3 forearm.
LABEL_COLORS = np.array([[0, 0, 0], [230, 60, 60], [60, 200, 80], [70, 110, 230]], dtype=np.uint8)

# MediaPipe hand skeleton over the 21 keypoints (wrist, thumb 1-4, index 1-4, middle, ring, pinky).
HAND_EDGES = (
    [(0, 1), (1, 2), (2, 3), (3, 4)]
    + [(b + i, b + i + 1) for b in (5, 9, 13, 17) for i in range(3)]
    + [(0, 5), (5, 9), (9, 13), (13, 17), (0, 17)]
)


def image_grid(images: list[np.ndarray], captions: list[str] | None = None, columns: int = 4, width: int = 320) -> np.ndarray:
    """Tile RGB uint8 images (each resized to ``width`` px wide) into one (H, W, 3) sheet with captions."""
    if not images:
        raise ValueError("image_grid needs at least one image")
    tiles = []
    for i, img in enumerate(images):
        h = int(round(img.shape[0] * width / img.shape[1]))
        tile = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA).copy()
        if captions:
            cv2.putText(tile, captions[i], (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(tile, captions[i], (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    h = max(t.shape[0] for t in tiles)
    tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % columns)
    rows = [np.concatenate([np.pad(t, ((0, h - t.shape[0]), (0, 0), (0, 0))) for t in tiles[r : r + columns]], axis=1) for r in range(0, len(tiles), columns)]
    return np.concatenate(rows, axis=0)


def overlay_labels(rgb: np.ndarray, labels: np.ndarray, alpha: float = 0.45) -> np.ndarray:
    """Blend a semantic label map (H, W) uint8 over an RGB image (H, W, 3); background stays as is."""
    colors = LABEL_COLORS[np.clip(labels, 0, len(LABEL_COLORS) - 1)].astype(np.float32)
    fg = (labels > 0)[..., None]
    out = np.where(fg, (1 - alpha) * rgb + alpha * colors, rgb)
    return out.astype(np.uint8)


def draw_keypoints(rgb: np.ndarray, uv: np.ndarray, visible: np.ndarray | None = None) -> np.ndarray:
    """Draw 21 hand keypoints ``uv`` (21, 2) with the skeleton; hidden ones (``visible`` False) hollow."""
    out = rgb.copy()
    visible = np.ones(len(uv), bool) if visible is None else visible
    pts = np.round(uv).astype(int)
    for a, b in HAND_EDGES:
        cv2.line(out, tuple(pts[a]), tuple(pts[b]), (255, 255, 0), 1, cv2.LINE_AA)
    for p, v in zip(pts, visible):
        cv2.circle(out, tuple(p), 3, (255, 0, 255) if v else (255, 255, 255), -1 if v else 1, cv2.LINE_AA)
    return out
