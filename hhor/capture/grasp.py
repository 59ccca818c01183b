"""A fixed grasp: the object is laid against the palm and each finger curls until it touches it.

Hands are driven through a small posing interface shared by the project's hand model and the shared rigged
WebXR hand: ``pose(flexion (5, 3), spread (5,) | None) -> (vertices (V, 3), keypoints (21, 3))`` in the
hand-canonical frame (wrist at the origin, fingers +y, palm facing +z), rows thumb, index, middle, ring,
pinky, columns the three bending joints from the palm outwards. ``faces`` (F, 3) is the mesh topology.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import open3d as o3d
import torch
import trimesh

from hhor.hand.model import HandLayer, HandModelData, flexion_axes

# MANO joint index (1..15) of each (finger, bending joint) of the flexion table.
FINGER_JOINTS = np.array([[13, 14, 15], [1, 2, 3], [4, 5, 6], [10, 11, 12], [7, 8, 9]])
# How one finger's curl angle is shared over its three joints (thumb first).
CURL_SHARE = np.array([[0.45, 0.7, 0.6], [1.0, 1.05, 0.7], [1.0, 1.05, 0.7], [1.0, 1.05, 0.7], [1.0, 1.05, 0.7]])
REST_CURL = 0.12  # radians: a relaxed open hand
MAX_CURL = 1.45


class PosableHand(Protocol):
    faces: np.ndarray

    def pose(self, flexion: np.ndarray, spread: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]: ...


class ModelHand:
    """The parametric hand model (open model or MANO) behind the posing interface, with fixed shape ``betas``."""

    def __init__(self, data: HandModelData, betas: np.ndarray | None = None):
        self.layer = HandLayer(data)
        self.betas = np.zeros(10) if betas is None else np.asarray(betas, float)
        self.axes = flexion_axes(data)  # (15, 3)
        # Spread (abduction) turns thumb, index and middle toward the thumb side, ring and pinky away from it;
        # a rotation about +z moves a right hand's fingers toward the pinky (-x), a left hand's toward the thumb.
        self.spread_axes = np.array([-1, -1, -1, 1, 1])[:, None] * np.array([0.0, 0.0, 1.0 if data.side == "right" else -1.0])
        self.faces = self.layer.faces

    def theta(self, flexion: np.ndarray, spread: np.ndarray | None = None) -> np.ndarray:
        """Axis-angle pose (45,) of a flexion table (5, 3) and optional MCP abduction (5,)."""
        pose = np.zeros((15, 3))
        for finger in range(5):
            for k, joint in enumerate(FINGER_JOINTS[finger]):
                pose[joint - 1] = flexion[finger, k] * self.axes[joint - 1]
            if spread is not None:
                pose[FINGER_JOINTS[finger, 0] - 1] += spread[finger] * self.spread_axes[finger]
        return pose.reshape(45)

    def pose(self, flexion: np.ndarray, spread: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        theta = torch.as_tensor(self.theta(flexion, spread), dtype=torch.float32)[None]
        betas = torch.as_tensor(self.betas, dtype=torch.float32)[None]
        with torch.no_grad():
            out = self.layer(theta, betas)
        return out.vertices[0].double().numpy(), out.keypoints[0].double().numpy()


@dataclass(frozen=True)
class Grasp:
    flexion: np.ndarray  # (5, 3) radians
    spread: np.ndarray  # (5,) radians
    object_to_hand: np.ndarray  # (4, 4) object frame -> hand-canonical frame
    hand_vertices: np.ndarray  # (V, 3) posed hand in the canonical frame
    keypoints: np.ndarray  # (21, 3) canonical frame


class _SignedDistance:
    """Signed distance to a mesh (negative inside), via Open3D's ray-casting scene."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)), o3d.core.Tensor(np.asarray(mesh.faces, np.uint32))
        )

    def __call__(self, points: np.ndarray) -> np.ndarray:
        query = o3d.core.Tensor(np.asarray(points, np.float32).reshape(-1, 3))
        return self.scene.compute_signed_distance(query).numpy().reshape(points.shape[:-1])


def _placement_rotation(mesh: trimesh.Trimesh, rng: np.random.Generator) -> np.ndarray:
    """Rotation laying the object's longest extent across the palm (x) and its thinnest along the palm normal (z)."""
    order = np.argsort(-np.asarray(mesh.extents))
    R = np.eye(3)[:, order].T  # rows: object axes that become x, y, z
    if np.linalg.det(R) < 0:
        R[2] *= -1
    spin = trimesh.transformations.rotation_matrix(rng.uniform(-0.3, 0.3), [0, 0, 1])[:3, :3]
    return spin @ R


def make_grasp(hand: PosableHand, mesh: trimesh.Trimesh, seed: int = 0, clearance: float = 0.0015) -> Grasp:
    """Grasp ``mesh`` (object frame, metres) with ``hand``.

    The object is laid against the palm (no hand vertex closer than ``clearance`` to it), then each finger,
    thumb included, curls (angles shared over its joints by ``CURL_SHARE``) until it would touch the object,
    or up to a closed hand when it never does.
    """
    rng = np.random.default_rng(seed)
    sdf = _SignedDistance(mesh)
    flexion = np.full((5, 3), REST_CURL) * CURL_SHARE
    spread = np.array([0.0, 0.06, 0.0, 0.05, 0.1]) + rng.normal(0, 0.02, 5)
    verts, keypoints = hand.pose(flexion, spread)

    R = _placement_rotation(mesh, rng)
    knuckles = keypoints[[5, 9, 13, 17]]
    centre = np.array([knuckles[:, 0].mean() * 0.6, 0.55 * knuckles[:, 1].mean(), 0.0])

    def min_distance(offset: float) -> float:
        T = trimesh.transformations.translation_matrix(centre + [0, 0, offset])
        T[:3, :3] = R
        return sdf(trimesh.transform_points(verts, np.linalg.inv(T))).min()

    lo, hi = 0.0, 0.3  # bisection on the height above the palm centre
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if min_distance(mid) >= clearance else (mid, hi)
    object_to_hand = trimesh.transformations.translation_matrix(centre + [0, 0, hi])
    object_to_hand[:3, :3] = R
    hand_to_object = np.linalg.inv(object_to_hand)

    curls = np.arange(REST_CURL, MAX_CURL + 1e-9, 0.04)
    for finger in range(5):
        moving = None
        best = curls[0]
        for curl in curls[1:]:
            trial = flexion.copy()
            trial[finger] = curl * CURL_SHARE[finger]
            v, _ = hand.pose(trial, spread)
            if moving is None:
                moving = np.linalg.norm(v - verts, axis=1) > 1e-7
            if sdf(trimesh.transform_points(v[moving], hand_to_object)).min() < clearance:
                break
            best = curl
        flexion[finger] = best * CURL_SHARE[finger]
    verts, keypoints = hand.pose(flexion, spread)
    return Grasp(flexion, spread, object_to_hand, verts, keypoints)
