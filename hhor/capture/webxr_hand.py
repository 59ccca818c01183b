"""Pose the real rigged WebXR "generic hand" mesh (``hhor/data/hands/webxr-generic-hand/{left,right}.glb``).

The hand tracker is fitted with its own parametric model; to test it on a hand that is *not* its own model we
render videos of this independent, artist-made skinned hand (MIT, (c) 2019 Amazon, see ``LICENSE.md`` beside the
files).  The two files are shipped in the package (:data:`hhor.data.WEBXR_HAND_DIR`, copied unchanged from the
project's shared material ``shared/hands/webxr-generic-hand``), so no ``../shared`` is needed.  This module holds

* a minimal GLB (binary glTF 2.0) reader -- header, JSON and BIN chunks, accessors/bufferViews (byteStride,
  componentType, normalized, matrix column padding), node TRS/matrix and hierarchy, skins -- enough for these two
  files (no pygltflib needed);
* :class:`RiggedHand`: the mesh expressed in the project's **hand-canonical frame**, posed by linear blend
  skinning with per-finger flexion (and optional spread), returning vertices and the 21 MediaPipe keypoints.

Hand-canonical frame (metres).  RIGHT hand: wrist joint at the origin, +y from the wrist toward the middle-finger
MCP, palm facing +z, thumb on the +x side.  LEFT hand: the mirror image across x = 0 (thumb on -x, palm still +z,
fingers still +y).  :meth:`RiggedHand.load` finds the rigid transform (rotation, det +1, plus translation, no
scale) from the file's own frame using the rest-pose joints only: origin = wrist, y = wrist -> middle
phalanx-proximal, z = +-(wrist->index MCP) x (wrist->pinky MCP) orthonormalised against y, with the sign that
puts the palm on +z (+ for the right hand, - for the left), x = y x z.  The palm side was checked independently
of that cross product (see ``tests/test_webxr_hand.py``) and by rendering: the joint frames' +Y axis (the
WebXR/OpenXR convention: -Z along the bone, +Y out of the back of the hand) maps to -z (mean z component -0.86),
the relaxed rest pose's fingers curl slightly toward +z, the opposed thumb sits in front of the palm (z > 0), and
at the palm centre the soft tissue is much thicker on +z (palm pad) than on -z (back of the hand).

Measured on the files (rest pose, canonical frame; left and right agree to < 1 mm unless noted):

* wrist joint -> middle-finger tip joint: 0.178 m (wrist -> middle MCP 0.092 m, middle MCP -> tip 0.086 m);
  the WebXR tip joints sit ~5 mm inside the fingertip skin, so the skin hand length is ~0.183 m plus the wrist
  stub -- an average adult hand;
* palm width: index MCP joint <-> pinky MCP joint 0.061 m (right 0.0607, left 0.0617); mesh width across the
  knuckles (slab at the middle-MCP height, thumb excluded) 0.082 m;
* mesh bounding box (right hand): x [-0.063, 0.079] (thumb side +x), y [-0.022, 0.190], z [-0.019, 0.065]; the
  mesh carries a ~2.2 cm wrist/forearm stub on -y beyond the wrist joint; at the palm centre the skin reaches
  z = -0.015 (back of the hand) and z = +0.038 (palm pad);
* 1,360 vertices, 2,314 triangles, consistent outward winding, not watertight (open at the wrist stub); all 21
  keypoints lie inside the mesh; the five tip joints carry no skin weight;
* the rest pose is a relaxed, almost flat open hand (fingers very slightly curled toward +z, thumb abducted and
  opposed in front of the palm, thumb keypoints at z = +0.02..+0.06).

The two files are mirror images of each other *as shapes* but not vertex for vertex: vertex order, faces and skin
weights differ.  After canonicalisation, left mirrored (x negated) vs right: symmetric nearest-vertex distance
mean 0.2 mm, max 0.6 mm; joints agree to < 0.5 mm except index-finger-metacarpal (7.4 mm) and the index MCP
(index-finger-phalanx-proximal, 3.4 mm).

Posing.  The glTF node hierarchy of these files is *flat* (all 25 joints are children of the Armature node), so
the kinematic chain is taken from the WebXR joint names: wrist -> thumb-metacarpal -> thumb-phalanx-proximal ->
thumb-phalanx-distal -> thumb-tip, and wrist -> <finger>-metacarpal -> -phalanx-proximal -> -intermediate ->
-distal -> -tip.  Each bending joint j gets a rigid rotation about an axis through its rest position p_j; the
posed world matrix is ``D_j @ W_j`` with ``D_j = D_parent @ T(p_j) R_j T(-p_j)`` (equivalent to composing the
rotation onto the joint's rest local rotation), and a vertex is skinned as ``sum_k w_k (D_jk W_jk IBM_jk) v``.
The finger ("metacarpal") joints that are not MediaPipe keypoints are never rotated.

* ``flexion`` (5, 3) radians; rows thumb, index, middle, ring, pinky; columns the three bending joints --
  fingers: phalanx-proximal (MCP), -intermediate (PIP), -distal (DIP); thumb: metacarpal (CMC),
  phalanx-proximal (MCP), phalanx-distal (IP).  Finger axis = normalize(bone x n) with bone the rest direction
  joint -> child joint and n = +z (palm normal), so positive flexion curls toward the palm (+z).  Thumb axis =
  normalize(bone x c) with c = normalize(+z - s x) (s = +1 right, -1 left): positive flexion brings the thumb
  toward the palm *and* across it toward the little finger (45 deg between the two).
* ``spread`` (5,) radians, optional: abduction about the palm normal through the MCP joint (phalanx-proximal) of
  the fingers and through the CMC (thumb-metacarpal) of the thumb.  Positive spreads the fingers apart: thumb,
  index and middle move toward the thumb side, ring and pinky toward the little-finger side.  Spread is applied
  after flexion at the same joint (``R_j = R_spread @ R_flex``), so the flexion plane turns with the finger.

Keypoints are in MediaPipe order (0 wrist, 1-4 thumb CMC/MCP/IP/TIP, 5-8 index MCP/PIP/DIP/TIP, 9-12 middle,
13-16 ring, 17-20 pinky) taken from the WebXR joints thumb-metacarpal/-phalanx-proximal/-phalanx-distal/-tip and
<finger>-phalanx-proximal/-intermediate/-distal/-tip.  Tip keypoints are the WebXR tip joints as they are (at the
end of the finger, ~5 mm inside the skin; no skin weights of their own; they follow the distal joint).  Faces index ``vertices``; no texture is used (the files have
UVs but only a flat grey material).
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hhor.data import WEBXR_HAND_DIR

__all__ = [
    "FINGERS",
    "JOINT_NAMES",
    "MEDIAPIPE_FROM_WEBXR",
    "GlbFile",
    "RiggedHand",
    "default_hand_path",
    "read_glb",
]

# --------------------------------------------------------------------------------------------------------------
# Minimal GLB reader
# --------------------------------------------------------------------------------------------------------------

_GLB_MAGIC = 0x46546C67  # b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942

# componentType -> (dtype, divisor used when ``normalized`` is true; None = cannot be normalized)
_COMPONENT_TYPES: dict[int, tuple[np.dtype, float | None]] = {
    5120: (np.dtype("<i1"), 127.0),
    5121: (np.dtype("<u1"), 255.0),
    5122: (np.dtype("<i2"), 32767.0),
    5123: (np.dtype("<u2"), 65535.0),
    5125: (np.dtype("<u4"), None),
    5126: (np.dtype("<f4"), None),
}
# accessor type -> (columns, rows) ; a column is a contiguous run of `rows` components
_ACCESSOR_TYPES: dict[str, tuple[int, int]] = {
    "SCALAR": (1, 1),
    "VEC2": (1, 2),
    "VEC3": (1, 3),
    "VEC4": (1, 4),
    "MAT2": (2, 2),
    "MAT3": (3, 3),
    "MAT4": (4, 4),
}


@dataclass
class GlbFile:
    """A parsed GLB: the glTF JSON document and the binary chunk, with accessor and node helpers."""

    path: Path
    gltf: dict
    bin: bytes

    def _fail(self, msg: str) -> ValueError:
        return ValueError(f"{self.path}: {msg}")

    # ---- accessors ---------------------------------------------------------------------------------------
    def accessor(self, index: int) -> np.ndarray:
        """Accessor ``index`` as an array of shape (count,) for SCALAR, (count, n) for VECn, (count, n, n) for
        MATn (row-major numpy matrices, i.e. glTF's column-major storage already transposed).  Integer data with
        ``normalized`` true is returned as float64 in [0, 1] / [-1, 1]; otherwise the stored dtype (float32 ->
        float64)."""
        accessors = self.gltf.get("accessors", [])
        if not 0 <= index < len(accessors):
            raise self._fail(f"accessor {index} does not exist ({len(accessors)} accessors)")
        acc = accessors[index]
        if "sparse" in acc:
            raise self._fail(f"accessor {index}: sparse accessors are not supported")
        try:
            dtype, norm_div = _COMPONENT_TYPES[acc["componentType"]]
            ncols, nrows = _ACCESSOR_TYPES[acc["type"]]
            count = int(acc["count"])
        except KeyError as e:
            raise self._fail(f"accessor {index}: bad or missing componentType/type/count ({e})") from None
        isz = dtype.itemsize
        # matrix columns are padded to 4-byte boundaries
        col_stride = nrows * isz if ncols == 1 else -(-nrows * isz // 4) * 4
        elem_size = col_stride * (ncols - 1) + nrows * isz
        if "bufferView" not in acc:
            data = np.zeros((count, ncols, nrows), dtype=dtype)
        else:
            views = self.gltf.get("bufferViews", [])
            bvi = acc["bufferView"]
            if not 0 <= bvi < len(views):
                raise self._fail(f"accessor {index}: bufferView {bvi} does not exist")
            bv = views[bvi]
            buf_i = bv.get("buffer", 0)
            buffers = self.gltf.get("buffers", [])
            if buf_i != 0 or not buffers or "uri" in buffers[0]:
                raise self._fail(f"bufferView {bvi}: only the GLB-embedded buffer 0 is supported")
            stride = int(bv.get("byteStride", 0)) or elem_size
            if stride < elem_size:
                raise self._fail(f"bufferView {bvi}: byteStride {stride} < element size {elem_size}")
            start = int(bv.get("byteOffset", 0)) + int(acc.get("byteOffset", 0))
            view_end = int(bv.get("byteOffset", 0)) + int(bv["byteLength"])
            need_end = start + (stride * (count - 1) + elem_size if count else 0)
            if need_end > view_end or view_end > len(self.bin):
                raise self._fail(f"accessor {index} reads past the end of its bufferView / the BIN chunk")
            if start % isz:
                raise self._fail(f"accessor {index}: misaligned byte offset {start}")
            data = np.ndarray(
                shape=(count, ncols, nrows),
                dtype=dtype,
                buffer=self.bin,
                offset=start,
                strides=(stride, col_stride, isz),
            ).copy()
        if acc.get("normalized", False):
            if norm_div is None:
                raise self._fail(f"accessor {index}: 'normalized' is invalid for componentType {acc['componentType']}")
            data = np.maximum(data.astype(np.float64) / norm_div, -1.0)
        elif data.dtype.kind == "f":
            data = data.astype(np.float64)
        if ncols == 1:
            return data[:, 0, 0] if nrows == 1 else data[:, 0, :]
        return np.ascontiguousarray(data.transpose(0, 2, 1))  # stored column-major -> row-major matrices

    # ---- nodes -------------------------------------------------------------------------------------------
    @property
    def nodes(self) -> list[dict]:
        return self.gltf.get("nodes", [])

    def node_local(self, index: int) -> np.ndarray:
        """Local 4x4 transform of node ``index`` (``matrix`` if given, else T * R * S)."""
        node = self.nodes[index]
        if "matrix" in node:
            m = np.asarray(node["matrix"], dtype=np.float64)
            if m.shape != (16,):
                raise self._fail(f"node {index}: matrix must have 16 numbers")
            return m.reshape(4, 4).T  # column-major
        t = np.asarray(node.get("translation", [0.0, 0.0, 0.0]), dtype=np.float64)
        q = np.asarray(node.get("rotation", [0.0, 0.0, 0.0, 1.0]), dtype=np.float64)  # x, y, z, w
        s = np.asarray(node.get("scale", [1.0, 1.0, 1.0]), dtype=np.float64)
        nq = np.linalg.norm(q)
        if not np.isfinite(nq) or nq < 1e-8:
            raise self._fail(f"node {index}: invalid rotation quaternion {q.tolist()}")
        m = np.eye(4)
        m[:3, :3] = _quat_to_matrix(q / nq) * s[None, :]
        m[:3, 3] = t
        return m

    def node_parents(self) -> np.ndarray:
        """Parent index of every node (-1 for roots)."""
        parents = np.full(len(self.nodes), -1, dtype=np.int64)
        for i, node in enumerate(self.nodes):
            for c in node.get("children", []):
                if not 0 <= c < len(self.nodes) or parents[c] != -1:
                    raise self._fail(f"node {i}: invalid or shared child {c}")
                parents[c] = i
        return parents

    def node_world(self) -> np.ndarray:
        """(N, 4, 4) world matrices of all nodes from the node hierarchy."""
        parents = self.node_parents()
        world: list[np.ndarray | None] = [None] * len(self.nodes)

        def get(i: int, depth: int = 0) -> np.ndarray:
            if world[i] is None:
                if depth > len(self.nodes):
                    raise self._fail("cycle in the node hierarchy")
                local = self.node_local(i)
                world[i] = local if parents[i] < 0 else get(int(parents[i]), depth + 1) @ local
            return world[i]

        return np.stack([get(i) for i in range(len(self.nodes))]) if self.nodes else np.zeros((0, 4, 4))


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def read_glb(path: str | Path) -> GlbFile:
    """Parse a binary glTF 2.0 file. Raises FileNotFoundError if missing, ValueError (naming the file) if corrupt."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"GLB file not found: {path}")
    raw = path.read_bytes()
    if len(raw) < 20:
        raise ValueError(f"{path}: too short to be a GLB file ({len(raw)} bytes)")
    magic, version, length = struct.unpack_from("<III", raw, 0)
    if magic != _GLB_MAGIC:
        raise ValueError(f"{path}: not a GLB file (bad magic {raw[:4]!r})")
    if version != 2:
        raise ValueError(f"{path}: unsupported GLB version {version}")
    if length > len(raw):
        raise ValueError(f"{path}: truncated GLB ({len(raw)} bytes, header says {length})")
    gltf = None
    bin_chunk = b""
    off = 12
    while off + 8 <= length:
        clen, ctype = struct.unpack_from("<II", raw, off)
        body = raw[off + 8 : off + 8 + clen]
        if len(body) != clen:
            raise ValueError(f"{path}: truncated chunk at byte {off}")
        if ctype == _CHUNK_JSON and gltf is None:
            try:
                gltf = json.loads(body.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                raise ValueError(f"{path}: invalid JSON chunk ({e})") from None
        elif ctype == _CHUNK_BIN and not bin_chunk:
            bin_chunk = body
        off += 8 + clen
    if not isinstance(gltf, dict):
        raise ValueError(f"{path}: no JSON chunk")
    return GlbFile(path=path, gltf=gltf, bin=bin_chunk)


# --------------------------------------------------------------------------------------------------------------
# WebXR hand
# --------------------------------------------------------------------------------------------------------------

FINGERS = ("thumb", "index", "middle", "ring", "pinky")

# The 25 WebXR hand joints, in the WebXR order (which is also a topological order of the kinematic chain).
JOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb-metacarpal",
    "thumb-phalanx-proximal",
    "thumb-phalanx-distal",
    "thumb-tip",
    *[
        f"{f}-finger-{part}"
        for f in FINGERS[1:]
        for part in ("metacarpal", "phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip")
    ],
)
_J = {n: i for i, n in enumerate(JOINT_NAMES)}

# Kinematic parent of every joint (the files' node hierarchy is flat, so this comes from the names).
_KINEMATIC_PARENT = np.array([-1, 0, 1, 2, 3] + [v for b in (5, 10, 15, 20) for v in (0, b, b + 1, b + 2, b + 3)])

# MediaPipe keypoint k = WebXR joint MEDIAPIPE_FROM_WEBXR[k]
MEDIAPIPE_FROM_WEBXR = np.array([0, 1, 2, 3, 4] + [v for b in (5, 10, 15, 20) for v in (b + 1, b + 2, b + 3, b + 4)])

# Bending joints, (5, 3): rows thumb..pinky, columns the three flexion joints; and each one's child (bone end).
_FLEX_JOINTS = np.array([[1, 2, 3]] + [[b + 1, b + 2, b + 3] for b in (5, 10, 15, 20)])
_SPREAD_JOINTS = np.array([1, 6, 11, 16, 21])
# +1: positive spread moves the finger toward the thumb side (radial); -1: toward the little-finger side
_SPREAD_SIGN = np.array([1.0, 1.0, 1.0, -1.0, -1.0])

def default_hand_path(side: str, directory: str | Path | None = None) -> Path:
    """``<directory>/<side>.glb``; ``directory`` None is the packaged copy (:data:`hhor.data.WEBXR_HAND_DIR`,
    ``hhor/data/hands/webxr-generic-hand``)."""
    side = _check_side(side)
    return Path(WEBXR_HAND_DIR if directory is None else directory) / f"{side}.glb"


def _check_side(side: str) -> str:
    s = str(side).lower()
    if s not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return s


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """3x3 rotation by ``angle`` (right-handed) about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


@dataclass(eq=False)
class RiggedHand:
    """The WebXR generic hand in the hand-canonical frame (see the module docstring), posable by LBS.

    All arrays are float64 / int64, in metres, in the canonical frame of ``side``; joint arrays are indexed in
    :data:`JOINT_NAMES` order (not the file's skin order).
    """

    side: str
    path: Path
    rest_vertices: np.ndarray  # (V, 3)
    rest_normals: np.ndarray  # (V, 3) unit
    faces: np.ndarray  # (F, 3) int64, winding as in the file (outward)
    skin_joints: np.ndarray  # (V, 4) int64 into JOINT_NAMES
    skin_weights: np.ndarray  # (V, 4), rows sum to 1
    rest_joint_matrices: np.ndarray  # (25, 4, 4) rest world matrix of every joint, canonical frame
    inverse_bind_matrices: np.ndarray  # (25, 4, 4), canonical frame
    canonical_from_file: np.ndarray  # (4, 4) rigid transform applied to the file's world frame
    flex_axes: np.ndarray = field(init=False)  # (5, 3, 3) unit flexion axis per finger and joint
    spread_axes: np.ndarray = field(init=False)  # (5, 3) unit spread axis per finger

    def __post_init__(self) -> None:
        p = self.rest_joints
        n = np.array([0.0, 0.0, 1.0])
        s = 1.0 if self.side == "right" else -1.0  # thumb-side sign of x
        axes = np.zeros((5, 3, 3))
        for f in range(5):
            for c in range(3):
                j = _FLEX_JOINTS[f, c]
                bone = _unit(p[j + 1] - p[j])  # the child of every bending joint is the next WebXR joint
                target = n if f > 0 else _unit(n - s * np.array([1.0, 0.0, 0.0]))
                axes[f, c] = _unit(np.cross(bone, target))
        self.flex_axes = axes
        # rotation about +z moves +y toward -x; radial (thumb side) is +x on the right hand
        self.spread_axes = (-s * _SPREAD_SIGN)[:, None] * n[None, :]

    # ---- loading -----------------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path | None = None, side: str | None = None) -> "RiggedHand":
        """Load ``path`` (a WebXR hand GLB) as hand ``side`` ('left' or 'right').

        ``path=None`` uses :func:`default_hand_path` (``side`` required); ``side=None`` takes it from the file
        name (``left.glb`` / ``right.glb``).  Raises FileNotFoundError / ValueError naming the file."""
        if path is None:
            if side is None:
                raise ValueError("RiggedHand.load needs a path or a side")
            path = default_hand_path(side)
        path = Path(path)
        if side is None:
            side = path.stem
        side = _check_side(side)
        glb = read_glb(path)
        try:
            return cls._from_glb(glb, side)
        except (KeyError, IndexError, TypeError) as e:
            raise ValueError(f"{path}: not a usable WebXR skinned hand ({type(e).__name__}: {e})") from None

    @classmethod
    def _from_glb(cls, glb: GlbFile, side: str) -> "RiggedHand":
        g = glb.gltf
        nodes = glb.nodes
        skinned = [i for i, nd in enumerate(nodes) if "mesh" in nd and "skin" in nd]
        if len(skinned) != 1:
            raise glb._fail(f"expected exactly one skinned mesh node, found {len(skinned)}")
        mesh_node = nodes[skinned[0]]
        prims = g["meshes"][mesh_node["mesh"]]["primitives"]
        if len(prims) != 1:
            raise glb._fail(f"expected one mesh primitive, found {len(prims)}")
        prim = prims[0]
        if prim.get("mode", 4) != 4:
            raise glb._fail("mesh primitive is not a triangle list")
        attrs = prim["attributes"]
        for a in ("POSITION", "JOINTS_0", "WEIGHTS_0"):
            if a not in attrs:
                raise glb._fail(f"mesh primitive lacks {a}")
        pos = glb.accessor(attrs["POSITION"])
        nv = len(pos)
        nrm = glb.accessor(attrs["NORMAL"]) if "NORMAL" in attrs else None
        if "indices" in prim:
            idx = glb.accessor(prim["indices"]).astype(np.int64)
        else:
            idx = np.arange(nv, dtype=np.int64)
        if idx.size % 3 or (idx.size and (idx.min() < 0 or idx.max() >= nv)):
            raise glb._fail("triangle indices are not a valid (F, 3) list into the vertices")
        faces = idx.reshape(-1, 3)
        joints = glb.accessor(attrs["JOINTS_0"]).astype(np.int64)
        weights = np.asarray(glb.accessor(attrs["WEIGHTS_0"]), dtype=np.float64)
        if joints.shape != (nv, 4) or weights.shape != (nv, 4):
            raise glb._fail("JOINTS_0 / WEIGHTS_0 must be VEC4 per vertex")

        skin = g["skins"][mesh_node["skin"]]
        skin_nodes = list(skin["joints"])
        if "inverseBindMatrices" in skin:
            ibm = glb.accessor(skin["inverseBindMatrices"])
        else:
            ibm = np.tile(np.eye(4), (len(skin_nodes), 1, 1))
        if ibm.shape != (len(skin_nodes), 4, 4):
            raise glb._fail("inverseBindMatrices do not match the skin's joints")
        names = [nodes[k].get("name", "") for k in skin_nodes]
        missing = [n for n in JOINT_NAMES if n not in names]
        if missing:
            raise glb._fail(f"skin lacks WebXR joints {missing}")
        order = np.array([names.index(n) for n in JOINT_NAMES])  # JOINT_NAMES index -> skin index
        skin_to_ours = np.full(len(skin_nodes), -1, dtype=np.int64)
        skin_to_ours[order] = np.arange(len(JOINT_NAMES))
        used = weights > 0
        if joints.min() < 0 or joints.max() >= len(skin_nodes) or (skin_to_ours[joints[used]] < 0).any():
            raise glb._fail("JOINTS_0 references joints outside the 25 WebXR joints")
        joints = np.where(used, skin_to_ours[joints], 0)
        wsum = weights.sum(1, keepdims=True)
        if (wsum <= 0).any():
            raise glb._fail("some vertices have no skin weight")
        weights = weights / wsum

        world = glb.node_world()
        W = world[np.array(skin_nodes)[order]]  # (25, 4, 4) rest world matrices, file frame
        ibm = ibm[order]
        C = cls._canonical_transform(W[:, :3, 3], side)
        Ci = np.linalg.inv(C)
        Wc = C @ W
        ibm_c = ibm @ Ci
        v_c = pos @ C[:3, :3].T + C[:3, 3]
        if nrm is not None:
            n_c = _unit(nrm @ C[:3, :3].T)
        else:
            n_c = _vertex_normals(v_c, faces)
        return cls(
            side=side,
            path=glb.path,
            rest_vertices=v_c,
            rest_normals=n_c,
            faces=faces,
            skin_joints=joints,
            skin_weights=weights,
            rest_joint_matrices=Wc,
            inverse_bind_matrices=ibm_c,
            canonical_from_file=C,
        )

    @staticmethod
    def _canonical_transform(p: np.ndarray, side: str) -> np.ndarray:
        """Rigid 4x4 taking the file frame to the hand-canonical frame, from rest joint positions p (25, 3)."""
        wrist = p[_J["wrist"]]
        y = _unit(p[_J["middle-finger-phalanx-proximal"]] - wrist)
        z = np.cross(p[_J["index-finger-phalanx-proximal"]] - wrist, p[_J["pinky-finger-phalanx-proximal"]] - wrist)
        z = _unit(z) * (1.0 if side == "right" else -1.0)
        z = _unit(z - (z @ y) * y)
        x = np.cross(y, z)
        R = np.stack([x, y, z])  # rows: canonical axes in file coordinates
        C = np.eye(4)
        C[:3, :3] = R
        C[:3, 3] = -R @ wrist
        return C

    # ---- properties --------------------------------------------------------------------------------------
    @property
    def rest_joints(self) -> np.ndarray:
        """(25, 3) rest joint positions in JOINT_NAMES order."""
        return self.rest_joint_matrices[:, :3, 3]

    @property
    def rest_keypoints(self) -> np.ndarray:
        """(21, 3) rest keypoints in MediaPipe order."""
        return self.rest_joints[MEDIAPIPE_FROM_WEBXR]

    @property
    def num_vertices(self) -> int:
        return len(self.rest_vertices)

    def dimensions(self) -> dict[str, float]:
        """Measured rest-pose sizes in metres."""
        p = self.rest_joints
        mcp = lambda f: p[_J[f"{f}-finger-phalanx-proximal"]]  # noqa: E731
        v = self.rest_vertices
        dom = self.skin_joints[np.arange(len(v)), self.skin_weights.argmax(1)]
        knuckle = ~np.isin(dom, [1, 2, 3, 4]) & (np.abs(v[:, 1] - mcp("middle")[1]) < 0.004)
        return {
            "wrist_to_middle_tip": float(np.linalg.norm(p[_J["middle-finger-tip"]] - p[0])),
            "wrist_to_middle_mcp": float(np.linalg.norm(mcp("middle") - p[0])),
            "middle_finger_length": float(np.linalg.norm(p[_J["middle-finger-tip"]] - mcp("middle"))),
            "palm_width_mcp_joints": float(np.linalg.norm(mcp("index") - mcp("pinky"))),
            "palm_width_mesh_at_knuckles": float(np.ptp(v[knuckle, 0])),
        }

    # ---- posing ------------------------------------------------------------------------------------------
    def joint_deltas(self, flexion: np.ndarray | None = None, spread: np.ndarray | None = None) -> np.ndarray:
        """(25, 4, 4) rigid transforms D_j (canonical frame) taking each joint's rest placement to its posed one."""
        flexion = np.zeros((5, 3)) if flexion is None else np.asarray(flexion, dtype=np.float64)
        if flexion.shape != (5, 3) or not np.isfinite(flexion).all():
            raise ValueError(f"flexion must be a finite (5, 3) array (thumb..pinky x 3 joints), got shape {flexion.shape}")
        if spread is not None:
            spread = np.asarray(spread, dtype=np.float64)
            if spread.shape != (5,) or not np.isfinite(spread).all():
                raise ValueError(f"spread must be a finite (5,) array, got shape {spread.shape}")
        rot = np.tile(np.eye(3), (len(JOINT_NAMES), 1, 1))
        for f in range(5):
            for c in range(3):
                if flexion[f, c] != 0.0:
                    j = _FLEX_JOINTS[f, c]
                    rot[j] = _axis_angle(self.flex_axes[f, c], flexion[f, c]) @ rot[j]
            if spread is not None and spread[f] != 0.0:
                j = _SPREAD_JOINTS[f]
                rot[j] = _axis_angle(self.spread_axes[f], spread[f]) @ rot[j]
        p = self.rest_joints
        D = np.zeros((len(JOINT_NAMES), 4, 4))
        for j in range(len(JOINT_NAMES)):
            local = np.eye(4)
            local[:3, :3] = rot[j]
            local[:3, 3] = p[j] - rot[j] @ p[j]  # rotation about an axis through the rest joint position
            parent = _KINEMATIC_PARENT[j]
            D[j] = local if parent < 0 else D[parent] @ local
        return D

    def skinning_matrices(self, flexion: np.ndarray | None = None, spread: np.ndarray | None = None) -> np.ndarray:
        """(25, 4, 4) glTF joint matrices ``posed_world_j @ inverse_bind_j`` in the canonical frame."""
        return self.joint_deltas(flexion, spread) @ self.rest_joint_matrices @ self.inverse_bind_matrices

    def skin(self, skinning_matrices: np.ndarray) -> np.ndarray:
        """Linear blend skinning of the rest vertices with (25, 4, 4) joint matrices -> (V, 3)."""
        M = np.einsum("vk,vkab->vab", self.skin_weights, skinning_matrices[self.skin_joints])  # (V, 4, 4)
        return np.einsum("vab,vb->va", M[:, :3, :3], self.rest_vertices) + M[:, :3, 3]

    def pose(self, flexion: np.ndarray, spread: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pose the hand: ``flexion`` (5, 3) and optional ``spread`` (5,) in radians (see the module docstring).

        Returns ``(vertices (V, 3), keypoints (21, 3))`` in the canonical frame, metres; keypoints in MediaPipe
        order.  Faces are :attr:`faces`."""
        D = self.joint_deltas(flexion, spread)
        verts = self.skin(D @ self.rest_joint_matrices @ self.inverse_bind_matrices)
        joints = np.einsum("jab,jb->ja", D[:, :3, :3], self.rest_joints) + D[:, :3, 3]
        return verts, joints[MEDIAPIPE_FROM_WEBXR]

    def pose_normals(self, flexion: np.ndarray, spread: np.ndarray | None = None) -> np.ndarray:
        """(V, 3) unit vertex normals of the posed mesh, skinned with the blended rotation parts."""
        S = self.skinning_matrices(flexion, spread)
        M = np.einsum("vk,vkab->vab", self.skin_weights, S[self.skin_joints][:, :, :3, :3])
        return _unit(np.einsum("vab,vb->va", M, self.rest_normals))


def _vertex_normals(v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    fn = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    return _unit(n + 1e-30)
