"""The wrist cut: where the hand ends and the forearm begins, and the forearm's image region.

The wrist-edge vertices are the hand-model vertices near the plane through the wrist joint whose normal is the
arm axis (wrist joint minus middle-finger MCP), and that the wrist joint drives. On a fitted hand mesh their
centre and principal axes give the *wrist plane*; the hand is the part of the mesh on the fingers' side of it,
and the forearm is approximated by the convex frustum swept from the wrist ring along the arm axis (radius
grown by ``forearm_margin``, widening by 40 % over its length like a forearm towards the elbow). Its image is
the convex hull of the projected frustum rings, which for an edge-on wrist is the half-plane cut by the line
through the projected wrist-edge vertices, bounded to the arm's width; it is clipped to the arm's side of the
line through the projected wrist centre across the projected arm axis, where the wider ring would poke past it.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from hhor.camera import project
from hhor.config import MasksConfig
from hhor.hand.model import HandModelData

WRIST, MIDDLE_MCP = 0, 4  # MANO joint order
_TAPER = 0.4  # forearm radius grows by this fraction from wrist to elbow
_RINGS = 6
_MIN_AXIS_PX = 3.0  # projected 5 cm of arm axis shorter than this: seen end-on, no wrist line


def wrist_edge_vertices(model: HandModelData, band_m: float = 0.004) -> np.ndarray:
    """Indices (k,) of the vertices within ``band_m`` of the wrist plane that the wrist joint drives most."""
    joints = model.joints
    axis = joints[WRIST] - joints[MIDDLE_MCP]
    axis /= np.linalg.norm(axis)
    height = (model.v_template - joints[WRIST]) @ axis
    ids = np.nonzero((np.abs(height) < band_m) & (model.weights.argmax(axis=1) == WRIST))[0]
    if len(ids) < 6:
        raise ValueError(f"hand model has only {len(ids)} wrist-edge vertices within {band_m} m of the wrist plane")
    return ids


class WristPlane(NamedTuple):
    """Wrist ring of a hand mesh: ``centre`` (3,), unit ``axis`` (3,) pointing into the forearm, ``ring`` (k, 3)."""

    centre: np.ndarray
    axis: np.ndarray
    ring: np.ndarray


def wrist_plane(vertices: np.ndarray, wrist_ids: np.ndarray) -> WristPlane:
    """Wrist plane of a hand mesh (V, 3) from its wrist-edge vertices: least-variance axis, away from the hand."""
    ring = vertices[wrist_ids]
    centre = ring.mean(axis=0)
    axis = np.linalg.svd(ring - centre)[2][-1]
    if (vertices.mean(axis=0) - centre) @ axis > 0:
        axis = -axis
    return WristPlane(centre, axis, ring)


def hand_side_faces(vertices: np.ndarray, faces: np.ndarray, plane: WristPlane) -> np.ndarray:
    """The faces (F', 3) with every vertex on the fingers' side of the wrist plane."""
    side = (vertices - plane.centre) @ plane.axis <= 0
    return faces[np.all(side[faces], axis=1)]


def forearm_region(plane: WristPlane, R: np.ndarray, T: np.ndarray, K: np.ndarray, height: int, width: int, cfg: MasksConfig) -> np.ndarray:
    """Image region (H, W) bool of the forearm frustum of one frame (hand pose ``R`` (3, 3), ``T`` (3,))."""
    s = np.linspace(0.0, 1.0, _RINGS)[:, None, None]
    radial = (plane.ring - plane.centre)[None] * cfg.forearm_margin * (1 + _TAPER * s)
    points = plane.centre + radial + s * cfg.forearm_length_m * plane.axis
    cam = points.reshape(-1, 3) @ R.T + T
    cam = cam[cam[:, 2] > 1e-2]
    mask = np.zeros((height, width), np.uint8)
    if len(cam) >= 3:
        hull = cv2.convexHull(np.round((project(cam, K) - 0.5) * 16).astype(np.int32))
        cv2.fillConvexPoly(mask, hull, 1, lineType=cv2.LINE_8, shift=4)
    region = mask.astype(bool)
    # A frustum wider than the wrist pokes past the wrist in an oblique view: keep the arm's side of the line
    # through the projected wrist centre, across the projected arm axis (when the arm is not seen end-on).
    ends = np.stack([plane.centre, plane.centre + 0.05 * plane.axis]) @ R.T + T
    if (ends[:, 2] > 1e-2).all():
        c, tip = project(ends, K)
        if np.linalg.norm(tip - c) > _MIN_AXIS_PX:
            yy, xx = np.mgrid[:height, :width]
            region &= (xx + 0.5 - c[0]) * (tip - c)[0] + (yy + 0.5 - c[1]) * (tip - c)[1] >= 0
    return region
