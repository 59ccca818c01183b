"""Parametric hand model with MANO's structure: data, ``.pkl`` input/output and a differentiable torch layer.

One :class:`HandLayer` drives both the project's open hand (:mod:`hhor.hand.template`, the default) and
official MANO ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` files, which are licence-bound and never shipped.

Kinematics (MANO order, 16 joints): 0 wrist; 1-3 index MCP, PIP, DIP; 4-6 middle; 7-9 pinky; 10-12 ring;
13-15 thumb CMC, MCP, IP. A pose is the axis-angle rotation (3,) of every joint relative to its parent,
expressed in the parent's frame, which at rest coincides with the model's canonical frame, so a rotation
``angle * axis`` with ``axis`` taken in the canonical frame (see :func:`flexion_axes`) bends that joint the
same way whatever its parents do. Keypoints (21) follow MediaPipe: 0 wrist; 1-4 thumb CMC, MCP, IP, tip;
5-8 index MCP, PIP, DIP, tip; 9-12 middle; 13-16 ring; 17-20 pinky. Tips are mesh vertices.

Canonical frame of the open hand (official MANO files keep their own frame): wrist joint at the origin,
fingers along +y, palm facing +z, the right hand's thumb on the +x side; the left hand is its mirror
across x = 0. Units: metres.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import pickle
import re
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp
import torch

NUM_JOINTS = 16
NUM_BETAS = 10
NUM_POSE = 45  # 15 non-root joints x 3
NUM_POSE_FEATURES = 135  # 15 non-root joints x 9 entries of (R - I)
ROOT_PARENT = 4294967295  # MANO's kintree_table entry for "no parent" (uint32 -1)

JOINT_NAMES = (
    "wrist",
    "index1", "index2", "index3",
    "middle1", "middle2", "middle3",
    "pinky1", "pinky2", "pinky3",
    "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
)  # fmt: skip
MANO_PARENTS = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)

KEYPOINT_NAMES = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip",
)  # fmt: skip
TIP_NAMES = ("thumb", "index", "middle", "ring", "pinky")
# Row i of the MediaPipe keypoints is row MANO_TO_MEDIAPIPE[i] of concat(joints (16), tips (5)).
MANO_TO_MEDIAPIPE = np.array([0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20])
# Fingertip vertices of official MANO meshes (778 vertices), thumb, index, middle, ring, pinky.
MANO_TIP_VERTEX_IDS = np.array([745, 317, 444, 556, 673])
MANO_NUM_VERTICES = 778
# Joint chain (MCP/CMC to distal joint) of each digit, in TIP_NAMES order.
DIGIT_JOINTS = np.array([[13, 14, 15], [1, 2, 3], [4, 5, 6], [10, 11, 12], [7, 8, 9]])

_ARRAY_FIELDS = (
    "v_template", "f", "weights", "J_regressor", "kintree_table", "shapedirs", "posedirs",
    "hands_components", "hands_mean",
)  # fmt: skip
_MIRROR = np.array([-1.0, 1.0, 1.0])  # reflection across the x = 0 plane


def _canonical_csc(matrix: Any) -> sp.csc_matrix:
    """Dense or sparse matrix as float64 csc with int32 indices (so equal models pickle to equal bytes)."""
    m = sp.csc_matrix(matrix, dtype=np.float64)
    parts = (np.asarray(m.data, np.float64), np.asarray(m.indices, np.int32), np.asarray(m.indptr, np.int32))
    return sp.csc_matrix(parts, shape=m.shape)


@dataclasses.dataclass(frozen=True, eq=False)
class HandModelData:
    """A hand model in MANO's ``.pkl`` layout (field names as in the official files).

    Attributes:
        v_template: (V, 3) float64 rest-pose vertices, metres.
        f: (F, 3) int64 triangles, outward normals by right-hand rule.
        weights: (V, 16) float64 skinning weights, rows sum to one.
        J_regressor: (16, V) scipy.sparse.csc_matrix, ``joints = J_regressor @ vertices``.
        kintree_table: (2, 16) int64, row 0 parent ids (root 4294967295), row 1 joint ids.
        shapedirs: (V, 3, 10) float64 shape blend shapes.
        posedirs: (V, 3, 135) float64 pose-corrective blend shapes.
        hands_components: (45, 45) float64 pose PCA basis, one component per row, largest variance first.
        hands_mean: (45,) float64 mean pose (axis-angle of joints 1..15).
        tip_vertex_ids: (5,) int64 fingertip vertices, thumb, index, middle, ring, pinky.
        side: "right" or "left".
    """

    v_template: np.ndarray
    f: np.ndarray
    weights: np.ndarray
    J_regressor: sp.csc_matrix
    kintree_table: np.ndarray
    shapedirs: np.ndarray
    posedirs: np.ndarray
    hands_components: np.ndarray
    hands_mean: np.ndarray
    tip_vertex_ids: np.ndarray
    side: str

    def __post_init__(self) -> None:
        """Normalise dtypes (see the attributes) and check shapes; ValueError names the bad field."""
        normalised = {
            "v_template": np.asarray(self.v_template, dtype=np.float64),
            "f": np.asarray(self.f, dtype=np.int64),
            "weights": np.asarray(self.weights, dtype=np.float64),
            "J_regressor": _canonical_csc(self.J_regressor),
            "kintree_table": np.asarray(self.kintree_table, dtype=np.int64),
            "shapedirs": np.asarray(self.shapedirs, dtype=np.float64),
            "posedirs": np.asarray(self.posedirs, dtype=np.float64),
            "hands_components": np.asarray(self.hands_components, dtype=np.float64),
            "hands_mean": np.asarray(self.hands_mean, dtype=np.float64),
            "tip_vertex_ids": np.asarray(self.tip_vertex_ids, dtype=np.int64),
        }
        for name, value in normalised.items():
            object.__setattr__(self, name, value)
        self._check()

    def _check(self) -> None:
        v = self.v_template.shape[0] if self.v_template.ndim == 2 else -1
        expected = {
            "v_template": (v, 3),
            "weights": (v, NUM_JOINTS),
            "J_regressor": (NUM_JOINTS, v),
            "kintree_table": (2, NUM_JOINTS),
            "shapedirs": (v, 3, NUM_BETAS),
            "posedirs": (v, 3, NUM_POSE_FEATURES),
            "hands_components": (NUM_POSE, NUM_POSE),
            "hands_mean": (NUM_POSE,),
            "tip_vertex_ids": (len(TIP_NAMES),),
        }
        if v < 4:
            raise ValueError(f"v_template must have shape (V, 3) with V >= 4, got {self.v_template.shape}")
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {getattr(self, name).shape}")
        if self.f.ndim != 2 or self.f.shape[1] != 3 or len(self.f) == 0:
            raise ValueError(f"f must have shape (F, 3) with F >= 1, got {self.f.shape}")
        if self.f.min() < 0 or self.f.max() >= v:
            raise ValueError(f"f indexes vertices outside [0, {v})")
        if self.tip_vertex_ids.min() < 0 or self.tip_vertex_ids.max() >= v:
            raise ValueError(f"tip_vertex_ids index vertices outside [0, {v})")
        if tuple(self.parents) != MANO_PARENTS:
            raise ValueError(f"kintree_table must encode MANO's joint tree {MANO_PARENTS}, got {tuple(self.parents)}")
        if self.side not in ("right", "left"):
            raise ValueError(f"side must be 'right' or 'left', got {self.side!r}")

    @property
    def parents(self) -> np.ndarray:
        """(16,) int64 parent of each joint (-1 for the root), in joint order."""
        table = self.kintree_table
        index = {int(joint): i for i, joint in enumerate(table[1])}
        return np.array([index.get(int(p), -1) for p in table[0]])  # ROOT_PARENT is no joint id

    @property
    def joints(self) -> np.ndarray:
        """(16, 3) rest-pose joints, ``J_regressor @ v_template``."""
        return np.asarray(self.J_regressor @ self.v_template)


def mirror_pose(aa: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """Mirror axis-angle rotations across the x = 0 plane: ``(x, y, z) -> (x, -y, -z)`` per joint.

    Args:
        aa: (..., 3k) numpy array or tensor.

    Returns:
        (..., 3k), same type (numpy results are float64).
    """
    if aa.shape[-1] % 3:
        raise ValueError(f"axis-angle must have a last dimension divisible by 3, got shape {tuple(aa.shape)}")
    if isinstance(aa, torch.Tensor):
        sign = torch.tensor([1.0, -1.0, -1.0], dtype=aa.dtype, device=aa.device)
    else:
        aa, sign = np.asarray(aa, dtype=np.float64), np.array([1.0, -1.0, -1.0])
    return (aa.reshape(*aa.shape[:-1], -1, 3) * sign).reshape(aa.shape)


def mirror_hand_model(data: HandModelData) -> HandModelData:
    """The hand mirrored across x = 0 (right <-> left): x negated, winding flipped, poses mirrored."""
    return dataclasses.replace(
        data,
        v_template=data.v_template * _MIRROR,
        f=data.f[:, ::-1].copy(),
        shapedirs=data.shapedirs * _MIRROR[:, None],
        # posedirs act on flatten(R - I); mirroring conjugates R by diag(-1, 1, 1), flipping entries (0,1), (0,2),
        # (1,0), (2,0) of each joint's 3x3 block, and the output x.
        posedirs=data.posedirs * _MIRROR[:, None] * np.tile(np.outer(_MIRROR, _MIRROR).reshape(9), 15),
        hands_components=mirror_pose(data.hands_components),
        hands_mean=mirror_pose(data.hands_mean),
        side="left" if data.side == "right" else "right",
    )


def flexion_axes(data: HandModelData) -> np.ndarray:
    """Unit flexion axis of each non-root joint, in the model's frame.

    ``pose[j - 1] = angle * axes[j - 1]`` with ``angle > 0`` curls joint ``j`` towards the palm. A finger bone
    ``d`` bends about ``d x n`` (``n`` the palm normal; for the open right hand the axis is about +x), the thumb
    about ``d x (f + 0.6 n)`` with ``f`` the unit part of the hand's long axis (wrist to middle MCP) normal to
    ``d``, so the thumb folds across the palm towards the fingers. ``n = (index MCP - wrist) x (pinky MCP -
    wrist)``, negated for a left hand, so this holds in any model frame, official MANO's included.

    Returns:
        (15, 3) float64, row ``j - 1`` for joint ``j``.
    """
    joints = data.joints
    tips = data.v_template[data.tip_vertex_ids]
    sign = 1.0 if data.side == "right" else -1.0
    normal = sign * np.cross(joints[1] - joints[0], joints[7] - joints[0])
    normal /= np.linalg.norm(normal)
    forward = joints[4] - joints[0]
    axes = np.zeros((NUM_JOINTS - 1, 3))
    for digit, chain in enumerate(DIGIT_JOINTS):
        ends = np.vstack([joints[chain], tips[digit]])
        for k, joint in enumerate(chain):
            bone = (ends[k + 1] - ends[k]) / np.linalg.norm(ends[k + 1] - ends[k])
            if digit == 0:
                across = forward - (forward @ bone) * bone
                axis = np.cross(bone, across / np.linalg.norm(across) + 0.6 * normal)
            else:
                axis = np.cross(bone, normal)
            axes[joint - 1] = axis / np.linalg.norm(axis)
    return axes


# ----------------------------------------------------------------------------------------------------------- files
class _ChumpyStandIn:
    """Takes the place of any ``chumpy`` class while unpickling; keeps the pickled state."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.state: Any = None

    def __setstate__(self, state: Any) -> None:
        self.state = state


class _MANOUnpickler(pickle.Unpickler):
    """Unpickler for MANO files: chumpy objects become stand-ins, old numpy/scipy module paths are mapped."""

    def find_class(self, module: str, name: str) -> Any:
        if module == "chumpy" or module.startswith("chumpy."):
            return _ChumpyStandIn
        if module.startswith("numpy.core"):
            module = "numpy._core" + module[len("numpy.core") :]
        if module.startswith("scipy.sparse") and hasattr(sp, name):
            return getattr(sp, name)
        return super().find_class(module, name)


def _unwrap_chumpy(value: Any, key: str) -> Any:
    """The array held by a chumpy stand-in (its state's ``'x'``), else ``value`` unchanged."""
    if not isinstance(value, _ChumpyStandIn):
        return value
    state = value.state
    if not isinstance(state, dict) or "x" not in state:
        raise ValueError(f"field {key!r} is a chumpy object without a stored array ('x')")
    return _unwrap_chumpy(state["x"], key)


def _side_from_name(path: Path) -> str | None:
    tokens = set(re.split(r"[^a-z]+", path.stem.lower()))
    found = tokens & {"right", "left"}
    return found.pop() if len(found) == 1 else None


def load_mano_pkl(path: str | os.PathLike, side: str | None = None) -> HandModelData:
    """Read a hand model in MANO's ``.pkl`` layout: our own files or official MANO files (chumpy not needed).

    Args:
        path: the ``.pkl`` file.
        side: "right"/"left"; None takes it from the file's ``side`` field, else from the file name
            (``MANO_RIGHT.pkl``). A side that contradicts the file is an error.

    Like any pickle, a model file can run code when loaded: load only files from a trusted source.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a pickle, a field missing or of the wrong shape, or the side unknown/contradictory.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"hand model file not found: {path}")
    try:
        with path.open("rb") as fh:
            raw = _MANOUnpickler(fh, encoding="latin1").load()
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: not a readable hand model pickle ({type(err).__name__}: {err})") from err
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected a pickled dict of model arrays, got {type(raw).__name__}")
    missing = [key for key in _ARRAY_FIELDS if key not in raw]
    if missing:
        raise ValueError(f"{path}: missing field(s) {', '.join(missing)}")
    try:
        fields = {key: _unwrap_chumpy(raw[key], key) for key in _ARRAY_FIELDS}
        stored = raw.get("side") or _side_from_name(path)
        if side is not None and stored is not None and side != stored:
            raise ValueError(f"requested side {side!r} but the file holds a {stored!r} hand")
        side = side or stored
        if side is None:
            raise ValueError("cannot tell the hand side (no 'side' field, no left/right in the name); pass side=")
        tips = raw.get("tip_vertex_ids")
        if tips is None:
            if np.shape(fields["v_template"])[0] != MANO_NUM_VERTICES:
                raise ValueError(f"no tip_vertex_ids and not a {MANO_NUM_VERTICES}-vertex MANO mesh")
            tips = MANO_TIP_VERTEX_IDS
        return HandModelData(**fields, tip_vertex_ids=tips, side=side)
    except (ValueError, TypeError) as err:
        raise ValueError(f"{path}: {err}") from err


def save_mano_pkl(data: HandModelData, path: str | os.PathLike) -> None:
    """Write ``data`` as a MANO-layout pickle (numpy arrays, csc J_regressor), atomically."""
    path = Path(path)
    payload = {key: getattr(data, key) for key in _ARRAY_FIELDS}
    payload["J_regressor"] = _canonical_csc(data.J_regressor)  # fresh: no cached flags in its pickled state
    payload["tip_vertex_ids"] = data.tip_vertex_ids
    payload["side"] = data.side
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with tmp.open("wb") as fh:
            pickle.dump(payload, fh, protocol=4)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@functools.lru_cache(maxsize=2)
def _open_hand(side: str) -> HandModelData:
    from hhor.hand.template import build_open_hand

    data = build_open_hand(side)
    for key in (*_ARRAY_FIELDS, "tip_vertex_ids"):
        value = getattr(data, key)
        (value.data if sp.issparse(value) else value).setflags(write=False)
    return data


def load_hand_model(path: str | os.PathLike | None = None, side: str = "right") -> HandModelData:
    """The hand model: None -> the open hand (built once per process, arrays read-only), else a MANO ``.pkl``."""
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    return _open_hand(side) if path is None else load_mano_pkl(path, side=side)


# ----------------------------------------------------------------------------------------------------------- torch
def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula ``R = I + sinc(t) K + 0.5 sinc(t/2)^2 K^2`` (K = [aa]x, t = |aa|), smooth at t = 0.

    Args:
        aa: (..., 3) axis-angle.

    Returns:
        (..., 3, 3) rotation matrices; exactly the identity for a zero vector, finite gradients everywhere.
    """
    if aa.shape[-1] != 3:
        raise ValueError(f"axis-angle must have shape (..., 3), got {tuple(aa.shape)}")
    theta2 = (aa * aa).sum(-1, keepdim=True)[..., None]  # (..., 1, 1)
    small = theta2 < 1e-8
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta2), theta2))
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    half_sinc = torch.sin(theta / 2.0) / (theta / 2.0)
    b = torch.where(small, 0.5 - theta2 / 24.0, 0.5 * half_sinc * half_sinc)
    x, y, z = aa.unbind(-1)
    zero = torch.zeros_like(x)
    K = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*aa.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device)
    return eye + a * K + b * (K @ K)


class HandOutput(NamedTuple):
    """Posed hand: ``vertices`` (B, V, 3), ``joints`` (B, 16, 3) MANO order, ``keypoints`` (B, 21, 3) MediaPipe."""

    vertices: torch.Tensor
    joints: torch.Tensor
    keypoints: torch.Tensor


class HandLayer(torch.nn.Module):
    """MANO forward model (shape and pose blend shapes, forward kinematics, linear blend skinning).

    ``v_shaped = v_template + shapedirs . betas``; ``J = J_regressor v_shaped``;
    ``v_posed = v_shaped + posedirs . flatten(R_j - I)_{j=1..15}``; world transforms ``(R^w_j, t_j)`` along the
    kinematic tree with ``x -> R^w_j x + t_j`` mapping rest to posed points; skinning
    ``v = v_posed + sum_j w_j ((R^w_j - I) v_posed + t_j)``, which equals MANO's ``sum_j w_j G_j v_posed`` for
    weights summing to one and keeps the rest pose bit-exact. Buffers are float32 (``.double()`` works); the
    device follows the module.

    Args:
        data: the model arrays.
        use_pca: ``pose`` holds coefficients of the first ``num_pca_comps`` rows of ``hands_components``.
        num_pca_comps: number of PCA coefficients when ``use_pca``.
        flat_hand_mean: True: zero pose is the flat template; False: ``hands_mean`` is added to the pose.
    """

    def __init__(
        self, data: HandModelData, use_pca: bool = False, num_pca_comps: int = NUM_POSE, flat_hand_mean: bool = True
    ):
        super().__init__()
        if use_pca and not 1 <= num_pca_comps <= NUM_POSE:
            raise ValueError(f"num_pca_comps must be in [1, {NUM_POSE}], got {num_pca_comps}")
        self.use_pca = use_pca
        self.num_pca_comps = num_pca_comps if use_pca else NUM_POSE
        self.flat_hand_mean = flat_hand_mean
        self.side = data.side
        v = data.v_template.shape[0]

        def buffer(name: str, array: np.ndarray, dtype: np.dtype = np.float32) -> None:
            self.register_buffer(name, torch.from_numpy(np.array(array, dtype=dtype)))

        buffer("v_template", data.v_template)
        buffer("shapedirs", data.shapedirs)  # (V, 3, 10)
        buffer("posedirs", data.posedirs.reshape(v * 3, NUM_POSE_FEATURES).T)  # (135, V*3)
        buffer("J_regressor", data.J_regressor.toarray())  # (16, V)
        buffer("weights", data.weights)  # (V, 16)
        buffer("hands_components", data.hands_components[: self.num_pca_comps])  # (C, 45)
        buffer("pose_mean", np.zeros(NUM_POSE) if flat_hand_mean else data.hands_mean)  # (45,)
        buffer("faces_buffer", data.f, np.int64)
        buffer("tip_vertex_ids", data.tip_vertex_ids, np.int64)
        buffer("keypoint_index", MANO_TO_MEDIAPIPE, np.int64)
        self.parents = tuple(int(p) for p in data.parents)

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) int64 triangles."""
        return self.faces_buffer.cpu().numpy()

    def _input(self, name: str, value: torch.Tensor | np.ndarray, batch: int | None, width: int) -> torch.Tensor:
        value = torch.as_tensor(value, dtype=self.v_template.dtype, device=self.v_template.device)
        if value.ndim != 2 or value.shape[1] != width or (batch is not None and value.shape[0] != batch):
            want = f"({'B' if batch is None else batch}, {width})"
            raise ValueError(f"{name} must have shape {want}, got {tuple(value.shape)}")
        return value

    def forward(
        self,
        pose: torch.Tensor,
        betas: torch.Tensor,
        global_orient: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
    ) -> HandOutput:
        """Pose and shape the hand.

        Args:
            pose: (B, 45) axis-angle of joints 1..15, or (B, num_pca_comps) PCA coefficients when ``use_pca``.
            betas: (B, 10) shape coefficients.
            global_orient: (B, 3) axis-angle about the wrist joint; None = identity.
            transl: (B, 3) translation added last; None = zero.

        Returns:
            HandOutput with vertices (B, V, 3), joints (B, 16, 3), keypoints (B, 21, 3).
        """
        pose = self._input("pose", pose, None, self.num_pca_comps)
        batch = pose.shape[0]
        betas = self._input("betas", betas, batch, NUM_BETAS)
        if self.use_pca:
            pose = pose @ self.hands_components
        pose = pose + self.pose_mean
        rot = axis_angle_to_matrix(pose.reshape(batch, NUM_JOINTS - 1, 3))  # (B, 15, 3, 3)
        if global_orient is not None:
            root = axis_angle_to_matrix(self._input("global_orient", global_orient, batch, 3))[:, None]
        else:
            root = torch.eye(3, dtype=pose.dtype, device=pose.device).expand(batch, 1, 3, 3)
        rot = torch.cat([root, rot], dim=1)  # (B, 16, 3, 3)

        v_shaped = self.v_template + torch.einsum("vcl,bl->bvc", self.shapedirs, betas)
        joints = torch.einsum("jv,bvc->bjc", self.J_regressor, v_shaped)  # (B, 16, 3)
        eye = torch.eye(3, dtype=pose.dtype, device=pose.device)
        features = (rot[:, 1:] - eye).reshape(batch, NUM_POSE_FEATURES)
        v_posed = v_shaped + (features @ self.posedirs).reshape(v_shaped.shape)

        world = [rot[:, 0]]
        offset = [joints[:, 0] - (rot[:, 0] @ joints[:, 0, :, None])[..., 0]]
        for j in range(1, NUM_JOINTS):
            p = self.parents[j]
            world.append(world[p] @ rot[:, j])
            offset.append(offset[p] + ((world[p] - world[j]) @ joints[:, j, :, None])[..., 0])
        delta_rot = torch.stack(world, dim=1) - eye  # (B, 16, 3, 3): R^w_j - I
        offset = torch.stack(offset, dim=1)  # (B, 16, 3): t_j

        blend_rot = (self.weights @ delta_rot.reshape(batch, NUM_JOINTS, 9)).reshape(batch, -1, 3, 3)
        vertices = v_posed + (blend_rot @ v_posed[..., None])[..., 0] + self.weights @ offset
        joints = joints + (delta_rot @ joints[..., None])[..., 0] + offset
        if transl is not None:
            transl = self._input("transl", transl, batch, 3)[:, None]
            vertices, joints = vertices + transl, joints + transl
        tips = vertices[:, self.tip_vertex_ids]
        keypoints = torch.cat([joints, tips], dim=1)[:, self.keypoint_index]
        return HandOutput(vertices, joints, keypoints)
