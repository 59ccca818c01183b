"""Coverage of a triangle mesh in a pinhole image (no shading): the silhouette of the hand prior, and which
flagged part of the mesh (e.g. its palm side) each pixel sees first (painter's algorithm on face depths)."""

from __future__ import annotations

import cv2
import numpy as np

from hhor.camera import project

_SHIFT = 4  # sub-pixel bits of cv2.fillConvexPoly
_SUPER = 4  # supersampling factor: cv2 fills every pixel a triangle touches, so fill finer and keep >= 50 %


def rasterize_mesh(vertices_cam: np.ndarray, faces: np.ndarray, K: np.ndarray, height: int, width: int, flagged: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (H, W) bool at least half covered by the projection of the mesh (4x supersampled), and the covered
    pixels (H, W) bool where most of the visible surface is of ``flagged`` faces.

    Faces are drawn far to near by mean depth, so the nearest face wins (exact for a mesh of small triangles).

    Args:
        vertices_cam: (V, 3) camera-frame vertices (OpenCV camera); triangles with a vertex at z <= 1 mm are
            skipped (a hand never comes that close).
        faces: (F, 3) int vertex indices.
        K: (3, 3) intrinsics.
        flagged: (F,) bool, or None (no face flagged).
    """
    faces = np.asarray(faces)
    value = np.where(np.zeros(len(faces), bool) if flagged is None else flagged, 2, 1).astype(np.uint8)
    depth = vertices_cam[faces, 2]
    uv = project(vertices_cam, K) * _SUPER - 0.5  # fine pixel (i, j) has its centre at (j + 0.5, i + 0.5)
    tris = np.round(uv[faces] * (1 << _SHIFT)).astype(np.int32)
    lo, hi = tris.min(axis=1), tris.max(axis=1)
    limit = np.array([width, height]) * _SUPER << _SHIFT
    ok = np.all(depth > 1e-3, axis=1) & np.all(hi >= 0, axis=1) & np.all(lo < limit, axis=1)
    order = np.nonzero(ok)[0][np.argsort(-depth[ok].mean(axis=1))]
    fine = np.zeros((height * _SUPER, width * _SUPER), np.uint8)
    for f in order:
        cv2.fillConvexPoly(fine, tris[f], int(value[f]), lineType=cv2.LINE_8, shift=_SHIFT)
    area = lambda m: cv2.resize(m.astype(np.float32), (width, height), interpolation=cv2.INTER_AREA)  # noqa: E731
    plain, marked = area(fine == 1), area(fine == 2)
    covered = plain + marked >= 0.5
    return covered, covered & (marked > plain)
