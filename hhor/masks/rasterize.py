"""Coverage of a triangle mesh in a pinhole image (no shading, no depth): the silhouette of the hand prior."""

from __future__ import annotations

import cv2
import numpy as np

from hhor.camera import project

_SHIFT = 4  # sub-pixel bits of cv2.fillConvexPoly
_SUPER = 4  # supersampling factor: cv2 fills every pixel a triangle touches, so fill finer and keep >= 50 %


def rasterize_mesh(vertices_cam: np.ndarray, faces: np.ndarray, K: np.ndarray, height: int, width: int) -> np.ndarray:
    """Pixels (H, W) bool at least half covered by the projection of the mesh (4x supersampled).

    Args:
        vertices_cam: (V, 3) camera-frame vertices (OpenCV camera); triangles with a vertex at z <= 1 mm are
            skipped (a hand never comes that close).
        faces: (F, 3) int vertex indices.
        K: (3, 3) intrinsics.
    """
    faces = np.asarray(faces)
    ok = np.all(vertices_cam[faces, 2] > 1e-3, axis=1)
    uv = project(vertices_cam, K) * _SUPER - 0.5  # fine pixel (i, j) has its centre at (j + 0.5, i + 0.5)
    tris = np.round(uv[faces[ok]] * (1 << _SHIFT)).astype(np.int32)
    lo, hi = tris.min(axis=1), tris.max(axis=1)
    limit = np.array([width, height]) * _SUPER << _SHIFT
    tris = tris[np.all(hi >= 0, axis=1) & np.all(lo < limit, axis=1)]
    fine = np.zeros((height * _SUPER, width * _SUPER), np.uint8)
    for tri in tris:
        cv2.fillConvexPoly(fine, tri, 255, lineType=cv2.LINE_8, shift=_SHIFT)
    return cv2.resize(fine, (width, height), interpolation=cv2.INTER_AREA) >= 128
