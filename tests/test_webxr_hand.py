"""Tests for hhor.capture.webxr_hand: the GLB reader and the posed real WebXR hand in the hand-canonical frame."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

import hhor
from hhor.capture.webxr_hand import JOINT_NAMES, MEDIAPIPE_FROM_WEBXR, RiggedHand, default_hand_path, read_glb
from hhor.data import WEBXR_HAND_DIR

HAND_DIR = WEBXR_HAND_DIR  # the copy packaged in hhor/data: no ../shared needed
SHARED_HAND_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "hands" / "webxr-generic-hand"

INDEX_JOINTS = [JOINT_NAMES.index(f"index-finger-{p}") for p in ("phalanx-proximal", "phalanx-intermediate", "phalanx-distal")]
TIPS = [4, 8, 12, 16, 20]


@pytest.fixture(scope="module")
def hands() -> dict[str, RiggedHand]:
    return {s: RiggedHand.load(HAND_DIR / f"{s}.glb", s) for s in ("left", "right")}


def _raw(side: str):
    """Raw file data, read independently of RiggedHand: positions, and world matrix of each joint by name."""
    g = read_glb(HAND_DIR / f"{side}.glb")
    prim = g.gltf["meshes"][0]["primitives"][0]
    pos = g.accessor(prim["attributes"]["POSITION"])
    world = g.node_world()
    by_name = {nd.get("name"): world[i] for i, nd in enumerate(g.nodes)}
    return pos, by_name


def _apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


# ---------------------------------------------------------------------------------------------------------------


def test_hand_is_packaged_with_its_licence():
    """The hand ships inside the package (no ../shared), with its MIT licence, and is the default path."""
    package = Path(hhor.__file__).resolve().parent
    for side in ("left", "right"):
        path = default_hand_path(side)
        assert path == HAND_DIR / f"{side}.glb" and path.is_file()
        assert path.resolve().is_relative_to(package / "data")
    assert default_hand_path("left", "/elsewhere") == Path("/elsewhere/left.glb")
    licence = (HAND_DIR / "LICENSE.md").read_text()
    assert "MIT License" in licence and "Amazon" in licence


@pytest.mark.skipif(not SHARED_HAND_DIR.is_dir(), reason="../shared is absent (only the provenance check needs it)")
def test_packaged_hand_is_the_shared_one():
    for name in ("left.glb", "right.glb", "LICENSE.md"):
        assert (HAND_DIR / name).read_bytes() == (SHARED_HAND_DIR / name).read_bytes(), name


def test_load_both_sides(hands):
    for side, h in hands.items():
        assert h.side == side
        assert h.rest_vertices.shape == (1360, 3)
        assert h.faces.ndim == 2 and h.faces.shape[1] == 3 and h.faces.min() >= 0 and h.faces.max() < 1360
        assert h.rest_normals.shape == (1360, 3)
        np.testing.assert_allclose(np.linalg.norm(h.rest_normals, axis=1), 1.0, atol=1e-6)
        np.testing.assert_allclose(h.skin_weights.sum(1), 1.0, atol=1e-6)
        assert h.skin_joints.min() >= 0 and h.skin_joints.max() < 25
        R = h.canonical_from_file[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)
        d = h.dimensions()
        assert 0.15 < d["wrist_to_middle_tip"] < 0.21
        assert 0.05 < d["palm_width_mcp_joints"] < 0.075
        assert 0.07 < d["palm_width_mesh_at_knuckles"] < 0.095
    # default path and side from the file name
    assert RiggedHand.load(side="right").path.resolve() == (HAND_DIR / "right.glb").resolve()
    assert RiggedHand.load(HAND_DIR / "left.glb").side == "left"


def test_zero_flexion_reproduces_rest_mesh(hands):
    for side, h in hands.items():
        pos, _ = _raw(side)
        expected = _apply(h.canonical_from_file, pos)
        np.testing.assert_allclose(h.rest_vertices, expected, atol=1e-12)
        v, kp = h.pose(np.zeros((5, 3)))
        np.testing.assert_allclose(v, expected, atol=1e-6)
        v2, _ = h.pose(np.zeros((5, 3)), spread=np.zeros(5))
        np.testing.assert_allclose(v2, v, atol=1e-15)
        np.testing.assert_allclose(h.skinning_matrices(), np.tile(np.eye(4), (25, 1, 1)), atol=1e-6)
        np.testing.assert_allclose(h.pose_normals(np.zeros((5, 3))), h.rest_normals, atol=1e-5)


def test_rest_keypoints_lie_on_joints(hands):
    import trimesh

    mp_names = ["wrist", "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal", "thumb-tip"] + [
        f"{f}-finger-{p}"
        for f in ("index", "middle", "ring", "pinky")
        for p in ("phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip")
    ]
    for side, h in hands.items():
        _, world = _raw(side)
        expected = np.array([_apply(h.canonical_from_file, world[n][:3, 3]) for n in mp_names])
        _, kp = h.pose(np.zeros((5, 3)))
        assert kp.shape == (21, 3)
        np.testing.assert_allclose(kp, expected, atol=1e-6)
        np.testing.assert_allclose(h.rest_keypoints, expected, atol=1e-12)
        assert [JOINT_NAMES[i] for i in MEDIAPIPE_FROM_WEBXR] == mp_names
        # joints are interior to the skin; tips ~5 mm inside the fingertip
        mesh = trimesh.Trimesh(h.rest_vertices, h.faces, process=False)
        assert mesh.contains(kp).all()
        d_tip = cKDTree(h.rest_vertices).query(kp[TIPS])[0]
        assert (d_tip < 0.012).all()


def test_canonical_frame(hands):
    for side, h in hands.items():
        kp = h.rest_keypoints
        np.testing.assert_allclose(kp[0], 0.0, atol=1e-12)  # wrist at origin
        assert abs(kp[9, 0]) < 1e-9 and abs(kp[9, 2]) < 1e-9 and kp[9, 1] > 0.08  # middle MCP on +y
        s = 1.0 if side == "right" else -1.0
        assert s * kp[4, 0] > 0.05 and s * kp[1:5, 0].min() > 0  # thumb on +x (right) / -x (left)
        assert s * kp[17:21, 0].max() < 0  # pinky on the other side
        assert (kp[1:, 1] > 0).all()  # everything distal to the wrist along +y
        # palm normal +z: flexion curls the fingertips toward +z (and back toward the wrist)
        _, kp_f = h.pose(np.full((5, 3), 0.6))
        assert (kp_f[TIPS[1:], 2] - kp[TIPS[1:], 2] > 0.04).all()
        assert (kp_f[TIPS[1:], 1] < kp[TIPS[1:], 1] - 0.02).all()
        # the thumb comes toward the palm and across it toward the little finger
        assert kp_f[4, 2] > kp[4, 2] and s * kp_f[4, 0] < s * kp[4, 0] - 0.02


def test_palm_side_independent_of_cross_product(hands):
    """The palm is on +z by evidence that does not use the frame's own cross product."""
    for h in hands.values():
        # WebXR joint frames: +Y points out of the back of the hand -> must map to -z
        y_axes = h.rest_joint_matrices[:, :3, 1]
        assert y_axes[:, 2].mean() < -0.7
        # the opposed thumb sits in front of the palm
        assert (h.rest_keypoints[1:5, 2] > 0.01).all()
        # palm centre: soft tissue of the palm pad (+z) is much thicker than the back of the hand (-z)
        v = h.rest_vertices
        dom = h.skin_joints[np.arange(len(v)), h.skin_weights.argmax(1)]
        centre = ~np.isin(dom, [1, 2, 3, 4]) & (v[:, 1] > 0.03) & (v[:, 1] < 0.07) & (np.abs(v[:, 0]) < 0.015)
        assert centre.sum() > 10
        assert v[centre, 2].max() > 1.5 * -v[centre, 2].min()
        # relaxed rest pose: fingertips slightly on the palm side of their MCPs
        kp = h.rest_keypoints
        assert np.mean(kp[[8, 12, 16, 20], 2] - kp[[5, 9, 13, 17], 2]) > 0


def test_left_mirrors_right(hands):
    """The files are mirror images as shapes (not vertex for vertex): compare point sets and joints."""
    L, R = hands["left"], hands["right"]
    mirror = np.array([-1.0, 1.0, 1.0])
    assert R.rest_vertices.shape == L.rest_vertices.shape
    for flex in (np.zeros((5, 3)), np.full((5, 3), 0.8)):
        vl, kl = L.pose(flex)
        vr, kr = R.pose(flex)
        d1 = cKDTree(vr).query(vl * mirror)[0]
        d2 = cKDTree(vl * mirror).query(vr)[0]
        assert max(d1.mean(), d2.mean()) < 1e-3 and max(d1.max(), d2.max()) < 5e-3
        assert np.linalg.norm(kl * mirror - kr, axis=1).max() < 6e-3
    assert np.linalg.norm(L.rest_joints * mirror - R.rest_joints, axis=1).max() < 8e-3
    dl, dr = L.dimensions(), R.dimensions()
    for k in dl:
        assert dl[k] == pytest.approx(dr[k], abs=2e-3)


def test_index_flexion_moves_only_index_vertices(hands):
    for h in hands.values():
        flex = np.zeros((5, 3))
        v0, k0 = h.pose(flex)
        flex[1] = [0.7, 0.9, 0.5]
        v1, k1 = h.pose(flex)
        on_index = (np.isin(h.skin_joints, INDEX_JOINTS) & (h.skin_weights > 0)).any(1)
        assert on_index.sum() > 50
        np.testing.assert_allclose(v1[~on_index], v0[~on_index], atol=1e-6)
        assert np.linalg.norm(v1[on_index] - v0[on_index], axis=1).max() > 0.02
        others = [i for i in range(21) if i not in (6, 7, 8)]
        np.testing.assert_allclose(k1[others], k0[others], atol=1e-9)  # MCP (5) rotates in place
        # rigid bones: segment lengths of the index chain are preserved
        chain = [5, 6, 7, 8]
        np.testing.assert_allclose(
            np.linalg.norm(np.diff(k1[chain], axis=0), axis=1), np.linalg.norm(np.diff(k0[chain], axis=0), axis=1), atol=1e-9
        )


def test_spread(hands):
    for side, h in hands.items():
        s = 1.0 if side == "right" else -1.0
        _, k0 = h.pose(np.zeros((5, 3)))
        _, k1 = h.pose(np.zeros((5, 3)), spread=np.full(5, 0.2))
        assert s * (k1[8, 0] - k0[8, 0]) > 0.005  # index toward the thumb side
        assert s * (k1[20, 0] - k0[20, 0]) < -0.005  # pinky toward the little-finger side
        assert s * (k1[4, 0] - k0[4, 0]) > 0.005  # thumb abducts away from the index
        np.testing.assert_allclose(k1[[0, 5, 9, 13, 17]], k0[[0, 5, 9, 13, 17]], atol=1e-9)
        np.testing.assert_allclose(k1[:, 2], k0[:, 2], atol=1e-9)  # rotation about the palm normal stays in-plane


def test_bad_inputs(hands, tmp_path):
    h = hands["right"]
    with pytest.raises(ValueError, match="flexion"):
        h.pose(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="spread"):
        h.pose(np.zeros((5, 3)), spread=np.zeros(4))
    with pytest.raises(ValueError, match="side"):
        RiggedHand.load(HAND_DIR / "right.glb", "middle")
    truncated = tmp_path / "truncated.glb"
    truncated.write_bytes((HAND_DIR / "right.glb").read_bytes()[:5000])
    with pytest.raises(ValueError, match="truncated.glb"):
        RiggedHand.load(truncated, "right")


def test_bad_path_raises_clear_errors(tmp_path):
    missing = tmp_path / "nope" / "right.glb"
    with pytest.raises(FileNotFoundError, match="nope"):
        RiggedHand.load(missing, "right")
    garbage = tmp_path / "garbage.glb"
    garbage.write_bytes(b"this is not a glb file at all, just text")
    with pytest.raises(ValueError, match="garbage.glb"):
        RiggedHand.load(garbage, "right")
    # a valid GLB without any skinned hand
    empty = tmp_path / "empty.glb"
    empty.write_bytes(_make_glb({"asset": {"version": "2.0"}, "nodes": [{"name": "a"}]}, b""))
    with pytest.raises(ValueError, match="empty.glb"):
        RiggedHand.load(empty, "left")


# ---- GLB reader on a synthetic file (no shared data needed) --------------------------------------------------


def _make_glb(doc: dict, bin_data: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    bin_data += b"\0" * (-len(bin_data) % 4)
    chunks = struct.pack("<II", len(js), 0x4E4F534A) + js
    if bin_data:
        chunks += struct.pack("<II", len(bin_data), 0x004E4942) + bin_data
    return struct.pack("<III", 0x46546C67, 2, 12 + len(chunks)) + chunks


def test_glb_reader_strides_normalized_matrices_and_hierarchy(tmp_path):
    rng = np.random.default_rng(0)
    n = 5
    pos = rng.normal(size=(n, 3)).astype("<f4")
    col = rng.integers(0, 256, size=(n, 4)).astype("<u1")
    idx = np.array([0, 1, 2, 2, 3, 4], dtype="<u2")
    mats = rng.normal(size=(2, 4, 4)).astype("<f4")
    # interleaved vertex buffer: 12 bytes position + 4 bytes colour, stride 16
    inter = b"".join(pos[i].tobytes() + col[i].tobytes() for i in range(n))
    blob = inter + idx.tobytes() + mats.transpose(0, 2, 1).tobytes()  # MAT4 stored column-major
    off_idx, off_mat = len(inter), len(inter) + idx.nbytes  # 80 + 12: 4-byte aligned
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(inter), "byteStride": 16},
            {"buffer": 0, "byteOffset": off_idx, "byteLength": idx.nbytes},
            {"buffer": 0, "byteOffset": off_mat, "byteLength": mats.nbytes},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3"},
            {"bufferView": 0, "byteOffset": 12, "componentType": 5121, "normalized": True, "count": n, "type": "VEC4"},
            {"bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR"},
            {"bufferView": 2, "componentType": 5126, "count": 2, "type": "MAT4"},
            {"bufferView": 0, "byteOffset": 12, "componentType": 5121, "count": n, "type": "VEC4"},
        ],
        "nodes": [
            {"name": "root", "children": [1], "translation": [1.0, 2.0, 3.0], "rotation": [0.0, 0.0, 0.7071067811865476, 0.7071067811865476]},
            {"name": "child", "matrix": [2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0.5, 0, 0, 1]},
        ],
    }
    path = tmp_path / "synthetic.glb"
    path.write_bytes(_make_glb(doc, blob))
    g = read_glb(path)
    np.testing.assert_allclose(g.accessor(0), pos.astype(np.float64))
    np.testing.assert_allclose(g.accessor(1), col / 255.0)
    np.testing.assert_array_equal(g.accessor(4), col)
    np.testing.assert_array_equal(g.accessor(2), idx)
    np.testing.assert_allclose(g.accessor(3), mats.astype(np.float64))
    world = g.node_world()
    # root: rotate 90 deg about z, then translate; child: uniform scale 2, translate 0.5 along its parent's x
    np.testing.assert_allclose(world[0][:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(world[1][:3, 3], [1.0, 2.5, 3.0], atol=1e-12)
    np.testing.assert_allclose(world[1][:3, :3], 2 * world[0][:3, :3], atol=1e-12)
    # an accessor running past its bufferView is rejected with the file's name
    doc["accessors"][2]["count"] = 600
    bad = tmp_path / "overrun.glb"
    bad.write_bytes(_make_glb(doc, blob))
    with pytest.raises(ValueError, match="overrun.glb"):
        read_glb(bad).accessor(2)
