"""The project's open hand: a MANO-layout parametric hand built from simple solids, free of MANO's licence.

Canonical frame (right hand): wrist joint at the origin, fingers along +y, palm facing +z, thumb on the +x
side; metres. The left hand is the exact mirror across x = 0 (:func:`hhor.hand.model.mirror_hand_model`).

Surface: a smooth union (polynomial smooth-min) of tapered capsules (phalanges, thumb metacarpal), a rounded
flattened palm slab, thenar/hypothenar ellipsoids and a closed wrist stub, sampled on a 1.5 mm grid, meshed by
marching cubes, decimated to about 2k vertices and lightly smoothed: one closed genus-0 manifold. Joints lie on
the capsule axes at the capsule junctions (MCP/PIP/DIP, thumb CMC/MCP/IP).

Rigging: skinning weights fall off with the squared distance to each bone (bone of joint j: segment from j to
its child, or to the fingertip axis end; the wrist joint owns the palm and wrist stub), top 4 kept.
``J_regressor`` rows are sparse convex combinations of the vertices around each joint (NNLS) reproducing the
joints. ``posedirs`` are zero: the open hand has no pose-corrective blend shapes.

Pose: flexion of each joint is ``angle * flexion_axes(data)[j - 1]`` with ``angle > 0`` curling towards the palm
(+x axis for the right hand's fingers); see :func:`hhor.hand.model.flexion_axes`. ``hands_mean`` and
``hands_components`` are the mean and principal directions (rows, largest variance first) of poses sampled,
with a fixed seed, from a synergy model: per-finger flexion shared over MCP/PIP/DIP, finger spread shrinking
as the hand closes, thumb opposition (CMC flexion, palmar abduction, pronation) and a little joint noise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import open3d as o3d
import scipy.optimize
import scipy.sparse as sp
import trimesh
from skimage.measure import marching_cubes

from hhor.hand.model import (
    DIGIT_JOINTS,
    MANO_PARENTS,
    NUM_JOINTS,
    NUM_POSE_FEATURES,
    ROOT_PARENT,
    HandModelData,
    flexion_axes,
    mirror_hand_model,
)

SHAPE_STEP = 0.045  # relative change per unit beta: beta = +-2 is a +-9 % change
GRID_STEP = 0.0015  # marching-cubes grid, metres
TARGET_TRIANGLES = 4000  # after decimation (about 2k vertices)
WEIGHT_SIGMA = 0.006  # metres: width of the skinning blend across a joint
WEIGHT_MIN = 0.01  # smaller skinning weights are dropped

# Digit geometry, rows in DIGIT_JOINTS order (thumb, index, middle, ring, pinky): base joint (MCP, thumb CMC),
# per-bone direction (azimuth from +y towards +x, elevation towards +z, degrees), bone lengths from the base to
# the fingertip axis end, and capsule radii at the base, the two distal joints and the tip.
_BASES = np.array([[0.0200, 0.0200, 0.0030], [0.0280, 0.0870, 0.0], [0.0065, 0.0930, 0.0],
                   [-0.0145, 0.0880, 0.0], [-0.0335, 0.0780, 0.0]])  # fmt: skip
_AZIMUTH = np.array([[50.0, 40.0, 36.0], [5.0, 5.0, 5.0], [0.5, 0.5, 0.5], [-5.0, -5.0, -5.0], [-11.0, -11.0, -11.0]])
_ELEVATION = np.array([[14.0, 8.0, 6.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
_LENGTHS = np.array([[0.044, 0.031, 0.0165], [0.041, 0.024, 0.013], [0.0455, 0.027, 0.014],
                     [0.0425, 0.0265, 0.0135], [0.033, 0.0185, 0.012]])  # fmt: skip
_RADII = np.array([[0.0125, 0.0105, 0.0098, 0.0090], [0.0092, 0.0083, 0.0075, 0.0070],
                   [0.0095, 0.0086, 0.0077, 0.0072], [0.0090, 0.0081, 0.0073, 0.0068],
                   [0.0080, 0.0072, 0.0065, 0.0061]])  # fmt: skip
# Palm slab: convex outline (x, y) of its core, rounded by _PALM_ROUND, core half thickness, centre z.
_PALM_OUTLINE = np.array([[-0.0240, 0.010], [0.0200, 0.010], [0.0310, 0.078], [0.0285, 0.087], [0.0065, 0.093],
                          [-0.0145, 0.088], [-0.0340, 0.078], [-0.0355, 0.068]])  # fmt: skip
_PALM_ROUND, _PALM_HALF, _PALM_Z = 0.011, 0.0025, 0.001
_WRIST_CENTRE, _WRIST_HALF, _WRIST_ROUND = np.array([0.0, -0.0085, 0.0]), np.array([0.029, 0.0235, 0.019]), 0.012


# ----------------------------------------------------------------------------------------------------- skeleton
def _skeleton() -> tuple[np.ndarray, np.ndarray]:
    """Joints (16, 3) in MANO order and the fingertip axis ends (5, 3), digits in DIGIT_JOINTS order."""
    joints = np.zeros((NUM_JOINTS, 3))
    tips = np.zeros((5, 3))
    az, el = np.radians(_AZIMUTH), np.radians(_ELEVATION)
    directions = np.stack([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)], axis=-1)  # (5, 3, 3)
    for digit, chain in enumerate(DIGIT_JOINTS):
        points = _BASES[digit] + np.cumsum(_LENGTHS[digit, :, None] * directions[digit], axis=0)
        joints[chain] = np.vstack([_BASES[digit], points[:2]])
        tips[digit] = points[2]
    return joints, tips


def _digit_points(joints: np.ndarray, tips: np.ndarray, digit: int) -> np.ndarray:
    """(4, 3) base joint, two distal joints and tip axis end of one digit."""
    return np.vstack([joints[DIGIT_JOINTS[digit]], tips[digit]])


# ---------------------------------------------------------------------------------------------------- surface
def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum with blend radius ``k``."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def _capsule(p: np.ndarray, a: np.ndarray, b: np.ndarray, ra: float, rb: float) -> np.ndarray:
    """Distance (N,) from ``p`` (N, 3) to a capsule from ``a`` to ``b`` whose radius tapers from ``ra`` to ``rb``."""
    ab = b - a
    t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - a - t[:, None] * ab, axis=1) - (ra + t * (rb - ra))


def _ellipsoid(p: np.ndarray, centre: np.ndarray, axes: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Approximate distance to an ellipsoid with orthonormal ``axes`` (3, 3 rows) and ``radii`` (3,)."""
    q = (p - centre) @ axes.T
    k0 = np.linalg.norm(q / radii, axis=1)
    k1 = np.linalg.norm(q / radii**2, axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def _round_box(p: np.ndarray, centre: np.ndarray, half: np.ndarray, rounding: float) -> np.ndarray:
    """Distance to an axis-aligned box of half extents ``half`` with edges rounded by ``rounding``."""
    q = np.abs(p - centre) - (half - rounding)
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0) - rounding


def _polygon(xy: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """Signed distance (N,) from points ``xy`` (N, 2) to a convex counter-clockwise polygon ``outline`` (M, 2)."""
    a, b = outline, np.roll(outline, -1, axis=0)
    ab = b - a  # (M, 2)
    ap = xy[:, None] - a  # (N, M, 2)
    t = np.clip((ap * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    dist = np.linalg.norm(ap - t[..., None] * ab, axis=-1).min(axis=1)
    inside = (ab[:, 0] * ap[..., 1] - ab[:, 1] * ap[..., 0] >= 0).all(axis=1)
    return np.where(inside, -dist, dist)


def _hand_sdf(axes: list[np.ndarray], joints: np.ndarray, tips: np.ndarray) -> np.ndarray:
    """Approximate signed distance of the right hand (negative inside) on the grid ``axes`` (x, y, z) -> (X, Y, Z)."""
    x, y, z = axes
    xy = np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1).reshape(-1, 2)
    outline = _polygon(xy, _PALM_OUTLINE).reshape(len(x), len(y), 1)
    across = np.abs(z - _PALM_Z) - _PALM_HALF
    palm = (np.sqrt(np.maximum(outline, 0.0) ** 2 + np.maximum(across, 0.0) ** 2)
            + np.minimum(np.maximum(outline, across), 0.0) - _PALM_ROUND).reshape(-1)  # fmt: skip
    p = np.stack(np.meshgrid(x, y, z, indexing="ij"), axis=-1).reshape(-1, 3)
    palm = _smin(palm, _round_box(p, _WRIST_CENTRE, _WRIST_HALF, _WRIST_ROUND), 0.015)
    thumb = _digit_points(joints, tips, 0)
    along = (thumb[1] - thumb[0]) / np.linalg.norm(thumb[1] - thumb[0])
    side = np.cross([0.0, 0.0, 1.0], along)
    side /= np.linalg.norm(side)
    frame = np.stack([along, side, np.cross(along, side)])
    thenar = _ellipsoid(p, thumb[0] + 0.45 * (thumb[1] - thumb[0]) + [-0.006, 0.0, 0.004], frame,
                        np.array([0.024, 0.014, 0.011]))  # fmt: skip
    hypothenar = _ellipsoid(p, np.array([-0.025, 0.040, 0.004]), np.eye(3), np.array([0.011, 0.028, 0.010]))
    palm = _smin(_smin(palm, thenar, 0.010), hypothenar, 0.010)
    digits = []
    for digit in range(5):
        points, r = _digit_points(joints, tips, digit), _RADII[digit]
        bones = [_capsule(p, points[k], points[k + 1], r[k], r[k + 1]) for k in range(3)]
        digits.append(_smin(_smin(bones[0], bones[1], 0.002), bones[2], 0.002))
    hand = _smin(palm, np.minimum.reduce(digits[1:]), 0.007)
    return _smin(hand, digits[0], 0.012).reshape(len(x), len(y), len(z))


def _surface(joints: np.ndarray, tips: np.ndarray) -> trimesh.Trimesh:
    """Closed manifold right-hand mesh with outward normals, about TARGET_TRIANGLES faces."""
    lo = np.array([-0.060, -0.045, -0.032])
    hi = np.array([0.110, 0.200, 0.048])
    axes = [np.arange(lo[i], hi[i] + GRID_STEP, GRID_STEP, dtype=np.float32) for i in range(3)]
    sdf = _hand_sdf(axes, joints.astype(np.float32), tips.astype(np.float32))
    if min(sdf[0].min(), sdf[-1].min(), sdf[:, 0].min(), sdf[:, -1].min(), sdf[..., 0].min(), sdf[..., -1].min()) <= 0:
        raise RuntimeError("hand surface reaches the sampling box; enlarge it")
    verts, faces, _, _ = marching_cubes(sdf, 0.0, spacing=(GRID_STEP,) * 3)
    dense = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(verts + lo), o3d.utility.Vector3iVector(faces))
    coarse = dense.simplify_quadric_decimation(target_number_of_triangles=TARGET_TRIANGLES)
    mesh = trimesh.Trimesh(np.asarray(coarse.vertices), np.asarray(coarse.triangles), process=True)
    trimesh.smoothing.filter_taubin(mesh, lamb=0.5, nu=-0.53, iterations=6)
    if mesh.volume < 0:
        mesh.invert()
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1):
        raise RuntimeError("open hand surface is not a single closed manifold")
    return mesh


# ----------------------------------------------------------------------------------------------------- rigging
def _bones(joints: np.ndarray, tips: np.ndarray) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """Segments owned by each joint: the wrist owns the wrist stub and the palm rays to every digit base."""
    owned: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in range(NUM_JOINTS)]
    owned[0].append((np.array([0.0, -0.03, 0.0]), joints[0]))
    for digit, chain in enumerate(DIGIT_JOINTS):
        points = _digit_points(joints, tips, digit)
        owned[0].append((joints[0], points[0]))
        for k, joint in enumerate(chain):
            owned[joint].append((points[k], points[k + 1]))
    return owned


def _skinning_weights(verts: np.ndarray, joints: np.ndarray, tips: np.ndarray) -> np.ndarray:
    """(V, 16) weights ``exp(-(d_j^2 - d_min^2) / sigma^2)`` of bone distances ``d_j``, top 4, rows sum to one."""
    dist = np.stack([np.min([_capsule(verts, a, b, 0.0, 0.0) for a, b in segments], axis=0)
                     for segments in _bones(joints, tips)], axis=1)  # fmt: skip
    w = np.exp(-(dist**2 - dist.min(axis=1, keepdims=True) ** 2) / WEIGHT_SIGMA**2)
    w[w < np.sort(w, axis=1)[:, -4:-3]] = 0.0
    w /= w.sum(axis=1, keepdims=True)
    w[w < WEIGHT_MIN] = 0.0
    return w / w.sum(axis=1, keepdims=True)


def _joint_regressor(verts: np.ndarray, joints: np.ndarray, near: int = 32) -> sp.csc_matrix:
    """(16, V) nonnegative rows summing to one over the ``near`` vertices nearest each joint, ``R v ~= joints``.

    Each row solves, by NNLS in millimetres, ``|V w - J|^2 + mu |w - 1/near|^2`` with a heavily weighted
    ``sum(w) = 1`` row; the small pull towards uniform weights spreads each row over many vertices.
    """
    mu, heavy = 0.03, 1e4
    rows = np.zeros((len(joints), len(verts)))
    for j, joint in enumerate(joints):
        ids = np.argsort(np.linalg.norm(verts - joint, axis=1))[:near]
        A = np.vstack([1e3 * verts[ids].T, heavy * np.ones(near), np.sqrt(mu) * np.eye(near)])
        b = np.concatenate([1e3 * joint, [heavy], np.full(near, np.sqrt(mu) / near)])
        w, _ = scipy.optimize.nnls(A, b)
        rows[j, ids] = w / w.sum()
    return sp.csc_matrix(rows)


def _tip_vertices(verts: np.ndarray, weights: np.ndarray, joints: np.ndarray, tips: np.ndarray) -> np.ndarray:
    """(5,) the vertex of each digit reaching furthest along its distal bone."""
    ids = []
    for digit, chain in enumerate(DIGIT_JOINTS):
        base, end = joints[chain[-1]], tips[digit]
        reach = (verts - base) @ (end - base)
        ids.append(int(np.argmax(np.where(weights[:, chain[-1]] > 0.5, reach, -np.inf))))
    return np.array(ids)


# -------------------------------------------------------------------------------------------------------- shape
def _blended_field(
    verts: np.ndarray,
    weights: np.ndarray,
    joints: np.ndarray,
    root: Callable[[np.ndarray], np.ndarray],
    offsets: np.ndarray,
    linear: np.ndarray,
) -> np.ndarray:
    """Per-vertex displacement ``sum_j w_j d_j(v)`` (V, 3) of per-bone displacement fields.

    ``d_0 = root(v)`` (the palm's field, (V, 3) -> (V, 3)); for j >= 1 an affine field
    ``d_j(v) = offsets[j] + linear[j] (v - J_j)`` with ``offsets`` (16, 3) and ``linear`` (16, 3, 3).
    """
    field = weights[:, :1] * root(verts)
    for j in range(1, NUM_JOINTS):
        field += weights[:, j : j + 1] * (offsets[j] + (verts - joints[j]) @ linear[j].T)
    return field


def _shape_dirs(verts: np.ndarray, weights: np.ndarray, joints: np.ndarray, tips: np.ndarray) -> np.ndarray:
    """Shape blend shapes (V, 3, 10), each a displacement per unit beta (``SHAPE_STEP`` relative change).

    - beta0 overall size: uniform scale about the wrist.
    - beta1 all digit lengths: every finger phalanx and the thumb's two phalanges stretch along their bone.
    - beta2 palm width: x scaled about x = 0, fading out towards the wrist stub; digits move with their base.
    - beta3 thickness: z scaled about the palm plane everywhere.
    - beta4 palm length: y above the wrist scaled; digits move with their base.
    - beta5..beta9 thumb (metacarpal and phalanges), index, middle, ring, pinky length.
    """
    zero_offsets, zero_linear = np.zeros((NUM_JOINTS, 3)), np.zeros((NUM_JOINTS, 3, 3))

    def global_linear(G: np.ndarray) -> np.ndarray:
        linear = np.broadcast_to(G, zero_linear.shape)
        return _blended_field(verts, weights, joints, lambda v: v @ G.T, joints @ G.T, linear)

    def stretch(stretched: set[int]) -> np.ndarray:
        offsets, linear = zero_offsets.copy(), zero_linear.copy()
        for digit, chain in enumerate(DIGIT_JOINTS):
            points, moved = _digit_points(joints, tips, digit), np.zeros(3)
            for k, joint in enumerate(chain):
                offsets[joint] = moved
                if joint in stretched:
                    bone = points[k + 1] - points[k]
                    linear[joint] = np.outer(bone, bone) / (bone @ bone)
                    moved = moved + bone
        return _blended_field(verts, weights, joints, lambda v: np.zeros_like(v), offsets, linear)

    def palm(root: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        offsets = zero_offsets.copy()
        for chain in DIGIT_JOINTS:
            offsets[chain] = root(joints[chain[:1]])
        return _blended_field(verts, weights, joints, root, offsets, zero_linear)

    def widen(v: np.ndarray) -> np.ndarray:  # x scaled, smoothly from none at y = -1 cm to full at y = 5 cm
        ramp = np.clip((v[:, 1] + 0.01) / 0.06, 0.0, 1.0)
        out = np.zeros_like(v)
        out[:, 0] = v[:, 0] * ramp**2 * (3.0 - 2.0 * ramp)
        return out

    def lengthen(v: np.ndarray, soft: float = 0.006) -> np.ndarray:  # y scaled above the wrist (softplus)
        out = np.zeros_like(v)
        out[:, 1] = soft * (np.logaddexp(0.0, v[:, 1] / soft) - np.log(2.0))
        return out

    fingers = {int(j) for j in DIGIT_JOINTS[1:].ravel()} | {int(j) for j in DIGIT_JOINTS[0, 1:]}
    dirs = [
        global_linear(np.eye(3)),
        stretch(fingers),
        palm(widen),
        global_linear(np.diag([0.0, 0.0, 1.0])),
        palm(lengthen),
        *[stretch({int(j) for j in chain}) for chain in DIGIT_JOINTS],
    ]
    return SHAPE_STEP * np.stack(dirs, axis=-1)


# --------------------------------------------------------------------------------------------------------- pose
def _pose_prior(data: HandModelData, samples: int = 4000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean pose (45,) and PCA basis (45, 45) of poses drawn from the synergy model (see the module docstring)."""
    rng = np.random.default_rng(seed)
    flex = flexion_axes(data)  # (15, 3)
    joints = data.joints
    normal = np.array([0.0, 0.0, 1.0])
    poses = np.zeros((samples, 15, 3))
    grasp = np.clip(rng.normal(0.3, 0.35, samples), -0.15, 1.1)
    spread = rng.normal(0.0, 0.12, samples) * (1.0 - 0.6 * np.clip(grasp, 0.0, 1.0))
    spread_share = {1: -1.0, 4: -0.2, 10: 0.8, 7: 1.4}  # per MCP; +z rotation moves a right finger ulnar (-x)
    for chain in DIGIT_JOINTS[1:]:
        curl = np.clip(grasp + rng.normal(0.0, 0.2, samples), -0.2, 1.15)
        angles = curl[:, None] * [1.2, 1.4, 0.9] + rng.normal(0.0, 0.06, (samples, 3))  # MCP, PIP, DIP
        poses[:, chain - 1] = angles[..., None] * flex[chain - 1]
        poses[:, chain[0] - 1] += (spread * spread_share[int(chain[0])])[:, None] * normal
    cmc, mcp, ip = DIGIT_JOINTS[0]
    metacarpal = joints[mcp] - joints[cmc]
    metacarpal /= np.linalg.norm(metacarpal)
    abduct = np.cross(metacarpal, normal)
    abduct /= np.linalg.norm(abduct)
    opposition = rng.uniform(0.0, 1.0, samples)
    thumb_curl = np.clip(0.5 * grasp + rng.uniform(-0.2, 0.6, samples), -0.2, 1.0)
    poses[:, cmc - 1] = (np.outer(0.4 * opposition + 0.1 * thumb_curl, flex[cmc - 1])
                         + np.outer(0.35 * opposition, abduct) + np.outer(0.3 * opposition, metacarpal))  # fmt: skip
    poses[:, mcp - 1] = np.outer(0.6 * thumb_curl, flex[mcp - 1])
    poses[:, ip - 1] = np.outer(0.8 * thumb_curl, flex[ip - 1])
    poses = poses.reshape(samples, 45) + rng.normal(0.0, 0.02, (samples, 45))
    mean = poses.mean(axis=0)
    _, _, components = np.linalg.svd(poses - mean, full_matrices=False)
    signs = np.sign(components[np.arange(45), np.abs(components).argmax(axis=1)])
    return mean, components * signs[:, None]


# -------------------------------------------------------------------------------------------------------- build
def build_open_hand(side: str = "right") -> HandModelData:
    """Build the open hand model (deterministic; a few seconds on two cores).

    Args:
        side: "right" or "left" (the mirror of the right hand across x = 0).

    Returns:
        HandModelData with about 2k vertices; see the module docstring for geometry, rig and parameters.
    """
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    joints, tips = _skeleton()
    mesh = _surface(joints, tips)
    verts, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    weights = _skinning_weights(verts, joints, tips)
    data = HandModelData(
        v_template=verts,
        f=faces,
        weights=weights,
        J_regressor=_joint_regressor(verts, joints),
        kintree_table=np.array([[ROOT_PARENT if p < 0 else p for p in MANO_PARENTS], range(NUM_JOINTS)]),
        shapedirs=_shape_dirs(verts, weights, joints, tips),
        posedirs=np.zeros((len(verts), 3, NUM_POSE_FEATURES)),
        hands_components=np.eye(45),
        hands_mean=np.zeros(45),
        tip_vertex_ids=_tip_vertices(verts, weights, joints, tips),
        side="right",
    )
    mean, components = _pose_prior(data)
    data = dataclasses.replace(data, hands_mean=mean, hands_components=components)
    return data if side == "right" else mirror_hand_model(data)
