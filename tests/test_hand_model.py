import dataclasses
import pickle
import sys
import types

import numpy as np
import pytest
import scipy.sparse as sp
import torch
import trimesh
from scipy.spatial.transform import Rotation

from hhor.hand.model import (
    DIGIT_JOINTS,
    KEYPOINT_NAMES,
    MANO_PARENTS,
    MANO_TIP_VERTEX_IDS,
    MANO_TO_MEDIAPIPE,
    HandLayer,
    axis_angle_to_matrix,
    flexion_axes,
    load_hand_model,
    load_mano_pkl,
    mirror_hand_model,
    mirror_pose,
    save_mano_pkl,
)
from hhor.hand.template import SHAPE_STEP, _skeleton, build_open_hand

FIELDS = ("v_template", "f", "weights", "kintree_table", "shapedirs", "posedirs", "hands_components", "hands_mean",
          "tip_vertex_ids")  # fmt: skip
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.fixture(scope="module")
def right():
    return load_hand_model(None, "right")


@pytest.fixture(scope="module")
def left():
    return build_open_hand("left")


@pytest.fixture(scope="module")
def layer(right):
    return HandLayer(right).double()


def run(layer, pose=None, betas=None, global_orient=None, transl=None):
    """Layer output as float64 numpy arrays for a single hand (all inputs 1-D, None = zeros)."""
    def batch(x, n):
        return torch.as_tensor(np.zeros(n) if x is None else x, dtype=torch.float64)[None]

    orient = None if global_orient is None else batch(global_orient, 3)
    with torch.no_grad():
        out = layer(batch(pose, 45), batch(betas, 10), orient, None if transl is None else batch(transl, 3))
    return [t[0].cpu().numpy() for t in out]


def descendants(joint):
    out = {joint}
    for j, p in enumerate(MANO_PARENTS):
        if p in out:
            out.add(j)
    return sorted(out)


def digit_bone_lengths(joints, vertices, tips):
    """(5, 4) per digit: wrist->base, then the three bones to the fingertip vertex."""
    rows = []
    for digit, chain in enumerate(DIGIT_JOINTS):
        points = np.vstack([joints[0], joints[chain], vertices[tips[digit]]])
        rows.append(np.linalg.norm(np.diff(points, axis=0), axis=1))
    return np.array(rows)


# ------------------------------------------------------------------------------------------------- template
def test_template_is_one_closed_outward_manifold(right):
    mesh = trimesh.Trimesh(right.v_template, right.f, process=False)
    assert 1000 <= len(right.v_template) <= 3000
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.body_count == 1 and mesh.euler_number == 2
    assert mesh.volume > 0  # outward normals


def test_template_has_adult_hand_proportions(right):
    v, joints = right.v_template, right.joints
    tips = v[right.tip_vertex_ids]
    assert 0.18 < np.linalg.norm(tips[2] - joints[0]) < 0.19  # wrist to middle fingertip
    mesh = trimesh.Trimesh(v, right.f, process=False)
    knuckles = mesh.section(plane_origin=[0, 0.08, 0], plane_normal=[0, 1, 0]).vertices
    assert 0.08 < np.ptp(knuckles[knuckles[:, 0] < 0.05, 0]) < 0.09  # palm width at the knuckles, thumb left out
    palm = mesh.section(plane_origin=[0, 0.05, 0], plane_normal=[0, 1, 0]).vertices
    assert 0.024 < np.ptp(palm[np.abs(palm[:, 0]) < 0.01, 2]) < 0.031  # palm thickness
    assert np.argmax(tips[:, 1]) == 2 and np.argmax(tips[:, 0]) == 0  # middle finger longest, thumb on +x
    mcp_height = joints[[4, 10, 1, 7], 1]  # middle, ring, index, pinky knuckles
    assert np.all(np.diff(mcp_height) < 0) and -0.035 < v[:, 1].min() < -0.025  # knuckle arc; wrist stub


def test_joint_regressor_reproduces_designed_joints(right):
    R = right.J_regressor
    assert sp.issparse(R) and R.min() >= 0
    np.testing.assert_allclose(np.asarray(R.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert np.all(np.diff(R.tocsr().indptr) >= 8) and np.all(np.diff(R.tocsr().indptr) <= 40)
    assert np.linalg.norm(R @ right.v_template - _skeleton()[0], axis=1).max() < 5e-4


def test_skinning_weights_are_convex_and_local(right):
    w = right.weights
    assert w.min() >= 0 and np.all((w > 0).sum(1) <= 4)
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-12)
    tips_owner = np.argmax(w[right.tip_vertex_ids], axis=1)
    np.testing.assert_array_equal(tips_owner, DIGIT_JOINTS[:, 2])  # fingertips follow the distal bones


def test_left_template_mirrors_right(right, left):
    assert left.side == "left"
    np.testing.assert_array_equal(left.v_template, right.v_template * [-1, 1, 1])
    np.testing.assert_array_equal(left.f, right.f[:, ::-1])
    assert trimesh.Trimesh(left.v_template, left.f, process=False).volume > 0
    np.testing.assert_allclose(flexion_axes(left), mirror_pose(flexion_axes(right)), atol=1e-12)


# ------------------------------------------------------------------------------------------------- layer
def test_zero_pose_and_betas_give_the_template_exactly(right):
    out = HandLayer(right)(torch.zeros(2, 45), torch.zeros(2, 10))
    expected = torch.from_numpy(right.v_template.astype(np.float32))
    assert torch.equal(out.vertices[0], expected) and torch.equal(out.vertices[1], expected)
    np.testing.assert_allclose(out.joints[0].numpy(), right.joints, atol=1e-6)


@pytest.mark.parametrize("joint", [4, 8, 13])
def test_rotating_a_joint_moves_only_its_subtree(layer, right, joint):
    pose = np.zeros((15, 3))
    pose[joint - 1] = [0.4, -0.3, 0.5]
    v, joints, _ = run(layer, pose.ravel())
    subtree = descendants(joint)
    on_subtree = right.weights[:, subtree].sum(1)
    still = on_subtree == 0
    assert still.sum() > 100
    np.testing.assert_array_equal(v[still], right.v_template[still].astype(np.float32).astype(np.float64))
    moved = np.linalg.norm(v - right.v_template, axis=1)[on_subtree > 0]
    assert np.mean(moved > 1e-5) > 0.99 and np.median(moved) > 2e-3
    others = [j for j in range(16) if j not in subtree[1:]]
    np.testing.assert_allclose(joints[others], (layer.J_regressor @ layer.v_template).numpy()[others], atol=1e-9,
                               err_msg="only descendants of the rotated joint may move")  # fmt: skip
    assert np.linalg.norm(joints[subtree[1:]] - right.joints[subtree[1:]], axis=1).min() > 1e-4


def test_rigid_vertices_follow_scipy_rotations(layer, right):
    rng = np.random.default_rng(3)
    pose = np.zeros((15, 3))
    pose[3], pose[4] = rng.normal(0, 0.5, 3), rng.normal(0, 0.5, 3)  # middle MCP (4) and PIP (5)
    orient, transl = rng.normal(0, 0.8, 3), np.array([0.1, -0.2, 0.5])
    v, _, _ = run(layer, pose.ravel(), global_orient=orient, transl=transl)
    rigid = right.weights[:, [5, 6]].sum(1) == 1  # vertices carried by the middle finger's two distal bones only
    assert rigid.sum() > 20
    J = right.joints
    R0, R4, R5 = (Rotation.from_rotvec(r) for r in (orient, pose[3], pose[4]))
    x = right.v_template[rigid]
    expected = R0.apply(R4.apply(R5.apply(x - J[5]) + J[5] - J[4]) + J[4] - J[0]) + J[0] + transl
    np.testing.assert_allclose(v[rigid], expected, atol=1e-9)


def test_pose_correctives_follow_mano_layout(right):
    """v_posed = v_template + posedirs . flatten(R_j - I) (row-major, joints 1..15), before skinning."""
    rng = np.random.default_rng(9)
    data = dataclasses.replace(right, posedirs=rng.normal(0, 1e-3, right.posedirs.shape))
    pose = np.zeros((15, 3))
    pose[12] = [0.3, 0.5, -0.2]  # thumb CMC (joint 13): vertices off the thumb are not skinned away
    v, _, _ = run(HandLayer(data).double(), pose.ravel())
    features = (Rotation.from_rotvec(pose).as_matrix() - np.eye(3)).reshape(135)
    still = data.weights[:, descendants(13)].sum(1) == 0
    expected = data.v_template + data.posedirs @ features
    np.testing.assert_allclose(v[still], expected[still], atol=1e-7)


def test_axis_angle_matches_scipy_and_is_smooth_at_zero():
    aa = torch.tensor(np.vstack([np.random.default_rng(0).normal(0, 1.5, (20, 3)), [[1e-6, 0, 0], [0, 0, 0]]]))
    expected = Rotation.from_rotvec(aa.numpy()).as_matrix()
    np.testing.assert_allclose(axis_angle_to_matrix(aa).numpy(), expected, atol=1e-12)
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (aa.clone().requires_grad_(),))
    assert torch.equal(axis_angle_to_matrix(torch.zeros(3)), torch.eye(3))


def test_gradients_are_finite_at_rest(right):
    layer = HandLayer(right)
    inputs = [torch.zeros(1, n, requires_grad=True) for n in (45, 10, 3, 3)]
    out = layer(*inputs)
    (out.vertices.square().sum() + out.keypoints.sum()).backward()
    for x in inputs:
        assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0


def test_keypoints_are_joints_and_tips_in_mediapipe_order(layer, right):
    v, joints, keypoints = run(layer, np.random.default_rng(1).normal(0, 0.3, 45))
    np.testing.assert_array_equal(keypoints, np.vstack([joints, v[right.tip_vertex_ids]])[MANO_TO_MEDIAPIPE])
    np.testing.assert_array_equal(keypoints[[0, 1, 5, 9, 13, 17]], joints[[0, 13, 1, 4, 10, 7]])
    names = {name: i for i, name in enumerate(KEYPOINT_NAMES)}
    np.testing.assert_array_equal(keypoints[[names[f"{d}_tip"] for d in ("thumb", "index", "middle", "ring", "pinky")]],
                                  v[right.tip_vertex_ids])  # fmt: skip


def test_positive_flexion_curls_towards_the_palm(layer, right):
    axes = flexion_axes(right)
    rest = right.v_template[right.tip_vertex_ids]
    for digit, chain in enumerate(DIGIT_JOINTS):
        pose = np.zeros((15, 3))
        pose[chain - 1] = 0.6 * axes[chain - 1]
        tip = run(layer, pose.ravel())[0][right.tip_vertex_ids[digit]]
        if digit == 0:
            assert tip[0] < rest[0, 0] - 0.03  # the thumb folds across the palm
        else:
            assert tip[2] > rest[digit, 2] + 0.03 and tip[1] < rest[digit, 1] - 0.02  # fingers curl to +z


@pytest.mark.parametrize("variant", ["open", "posedirs+pca"])
def test_left_layer_mirrors_right(right, left, variant):
    rng = np.random.default_rng(2)
    options = {}
    if variant != "open":  # mirror_hand_model must also mirror pose correctives and the PCA pose space
        right = dataclasses.replace(right, posedirs=rng.normal(0, 1e-3, right.posedirs.shape))
        left, options = mirror_hand_model(right), {"use_pca": True, "num_pca_comps": 45, "flat_hand_mean": False}
    pose, betas = rng.normal(0, 0.4, 45), rng.normal(0, 1, 10)
    orient, transl = rng.normal(0, 0.5, 3), rng.normal(0, 0.1, 3)
    expect = run(HandLayer(right, **options).double(), pose, betas, orient, transl)
    left_pose = pose if options else mirror_pose(pose)  # PCA coefficients are shared, the basis is mirrored
    got = run(HandLayer(left, **options).double(), left_pose, betas, mirror_pose(orient), transl * [-1, 1, 1])
    for e, g in zip(expect, got):
        np.testing.assert_allclose(g, e * [-1, 1, 1], atol=1e-9)


def test_pca_pose_space(right):
    C = right.hands_components
    np.testing.assert_allclose(C @ C.T, np.eye(45), atol=1e-10)
    coeffs = np.random.default_rng(4).normal(0, 0.5, 45)
    plain, pca = HandLayer(right).double(), HandLayer(right, use_pca=True).double()
    np.testing.assert_allclose(run(pca, coeffs)[0], run(plain, coeffs @ C)[0], atol=1e-7)  # float32 buffers
    few = HandLayer(right, use_pca=True, num_pca_comps=6, flat_hand_mean=False).double()
    with torch.no_grad():
        v_few = few(torch.tensor(coeffs[None, :6]), torch.zeros(1, 10, dtype=torch.float64)).vertices[0].numpy()
    np.testing.assert_allclose(v_few, run(plain, right.hands_mean + coeffs[:6] @ C[:6])[0], atol=1e-7)
    curl = (right.hands_mean.reshape(15, 3) * flexion_axes(right)).sum(1)
    assert np.all(curl[DIGIT_JOINTS[1:].ravel() - 1] > 0.1)  # the mean pose is relaxed and slightly flexed


# ------------------------------------------------------------------------------------------------- shape
def test_joints_are_linear_in_betas(layer):
    rng = np.random.default_rng(5)
    b1, b2 = rng.normal(0, 1, 10), rng.normal(0, 1, 10)
    j0, j1, j2, j12 = (run(layer, betas=b)[1] for b in (np.zeros(10), b1, b2, b1 + 2 * b2))
    np.testing.assert_allclose(j12 - j0, (j1 - j0) + 2 * (j2 - j0), atol=1e-12)


def test_bone_lengths_change_smoothly_with_each_beta(layer, right):
    for k in range(10):
        lengths = [digit_bone_lengths(*run(layer, betas=t * np.eye(10)[k])[1::-1], right.tip_vertex_ids)
                   for t in (-1, 0, 1)]  # fmt: skip
        first, second = lengths[2] - lengths[0], lengths[2] - 2 * lengths[1] + lengths[0]
        assert np.abs(first).max() > 1e-4, f"beta{k} has no effect"
        assert np.abs(second).max() < 0.05 * np.abs(first).max(), f"beta{k} is not smooth"


def test_overall_size_beta_scales_everything(layer, right):
    rest = digit_bone_lengths(*run(layer)[1::-1], right.tip_vertex_ids)
    grown = digit_bone_lengths(*run(layer, betas=2 * np.eye(10)[0])[1::-1], right.tip_vertex_ids)
    np.testing.assert_allclose(grown / rest, 1 + 2 * SHAPE_STEP, rtol=1e-6)  # float32 buffers


@pytest.mark.parametrize("digit", range(5))
def test_digit_length_betas_change_only_their_digit(layer, right, digit):
    rest = digit_bone_lengths(*run(layer)[1::-1], right.tip_vertex_ids)
    longer = digit_bone_lengths(*run(layer, betas=2 * np.eye(10)[5 + digit])[1::-1], right.tip_vertex_ids)
    ratio = longer / rest
    assert np.all((ratio[digit, 1:] > 1.07) & (ratio[digit, 1:] < 1.11))  # beta = 2: about +9 %
    others = np.delete(ratio, digit, axis=0)
    assert np.abs(others - 1).max() < 1e-3 and np.abs(ratio[digit, 0] - 1) < 5e-3


# ------------------------------------------------------------------------------------------------- files
def test_mano_pkl_round_trips_bitwise(right, tmp_path):
    first, second = tmp_path / "hand.pkl", tmp_path / "again.pkl"
    save_mano_pkl(right, first)
    loaded = load_mano_pkl(first)
    for name in FIELDS:
        a, b = getattr(right, name), getattr(loaded, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    R, L = right.J_regressor, loaded.J_regressor
    assert isinstance(L, sp.csc_matrix) and (R != L).nnz == 0
    assert loaded.side == "right"
    save_mano_pkl(loaded, second)
    assert first.read_bytes() == second.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again.pkl", "hand.pkl"]  # no temporary left behind


def fake_official_mano(rng):
    """Arrays shaped like MANO_*.pkl (778 vertices), with official dtypes and no tip ids or side."""
    v = 778
    return {
        "v_template": rng.normal(0, 0.05, (v, 3)),
        "f": rng.integers(0, v, (1538, 3)).astype(np.uint32),
        "weights": rng.dirichlet(np.ones(16), v),
        "J_regressor": sp.csc_matrix(sp.random(16, v, density=0.02, random_state=0)),
        "kintree_table": np.array([[4294967295 if p < 0 else p for p in MANO_PARENTS], range(16)]),
        "shapedirs": rng.normal(0, 1e-3, (v, 3, 10)),
        "posedirs": rng.normal(0, 1e-3, (v, 3, 135)),
        "hands_components": rng.normal(0, 1, (45, 45)),
        "hands_mean": rng.normal(0, 0.2, 45),
        "bs_style": "lbs",
    }


def test_official_mano_pickle_with_chumpy_objects_loads(tmp_path, monkeypatch):
    class Ch:  # mimics chumpy.ch.Ch: pickles its __dict__ (array under 'x') minus caches
        def __init__(self, x):
            self.x, self.dterms, self._cache = x, ("x",), {}

        def __getstate__(self):
            return {k: v for k, v in self.__dict__.items() if k != "_cache"}

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    package, module = types.ModuleType("chumpy"), types.ModuleType("chumpy.ch")
    module.Ch = Ch
    monkeypatch.setitem(sys.modules, "chumpy", package)
    monkeypatch.setitem(sys.modules, "chumpy.ch", module)
    arrays = fake_official_mano(np.random.default_rng(6))
    path = tmp_path / "MANO_LEFT.pkl"
    path.write_bytes(pickle.dumps({**arrays, "shapedirs": Ch(arrays["shapedirs"])}, protocol=2))
    monkeypatch.delitem(sys.modules, "chumpy.ch")
    monkeypatch.delitem(sys.modules, "chumpy")

    data = load_mano_pkl(path)
    assert "chumpy" not in sys.modules
    np.testing.assert_array_equal(data.shapedirs, arrays["shapedirs"])
    np.testing.assert_array_equal(data.J_regressor.toarray(), arrays["J_regressor"].toarray())
    np.testing.assert_array_equal(data.tip_vertex_ids, MANO_TIP_VERTEX_IDS)
    assert data.side == "left" and data.f.dtype == np.int64
    out = HandLayer(data)(torch.zeros(1, 45), torch.zeros(1, 10))
    assert out.vertices.shape == (1, 778, 3) and out.keypoints.shape == (1, 21, 3)
    with pytest.raises(ValueError, match="MANO_LEFT.pkl.*side"):
        load_mano_pkl(path, side="right")


def test_bad_files_give_clear_errors(right, tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pkl"):
        load_mano_pkl(tmp_path / "nope.pkl")
    text = tmp_path / "text.pkl"
    text.write_text("not a pickle")
    with pytest.raises(ValueError, match="text.pkl.*not a readable"):
        load_mano_pkl(text)
    arrays = fake_official_mano(np.random.default_rng(7))
    partial = tmp_path / "partial_right.pkl"
    partial.write_bytes(pickle.dumps({k: v for k, v in arrays.items() if k not in ("weights", "posedirs")}))
    with pytest.raises(ValueError, match="partial_right.pkl: missing field.*weights, posedirs"):
        load_mano_pkl(partial)
    misshapen = tmp_path / "bad_right.pkl"
    misshapen.write_bytes(pickle.dumps({**arrays, "shapedirs": arrays["shapedirs"][..., :5]}))
    with pytest.raises(ValueError, match=r"bad_right.pkl: shapedirs must have shape \(778, 3, 10\)"):
        load_mano_pkl(misshapen)
    anonymous = tmp_path / "hand.pkl"
    anonymous.write_bytes(pickle.dumps(arrays))
    with pytest.raises(ValueError, match="cannot tell the hand side"):
        load_mano_pkl(anonymous)
    assert load_mano_pkl(anonymous, side="right").side == "right"


def test_bad_layer_inputs_give_clear_errors(right):
    layer = HandLayer(right)
    with pytest.raises(ValueError, match=r"pose must have shape \(B, 45\), got \(1, 48\)"):
        layer(torch.zeros(1, 48), torch.zeros(1, 10))
    with pytest.raises(ValueError, match=r"betas must have shape \(2, 10\)"):
        layer(torch.zeros(2, 45), torch.zeros(1, 10))
    with pytest.raises(ValueError, match=r"transl must have shape \(1, 3\)"):
        layer(torch.zeros(1, 45), torch.zeros(1, 10), transl=torch.zeros(3))
    with pytest.raises(ValueError, match=r"pose must have shape \(B, 6\)"):
        HandLayer(right, use_pca=True, num_pca_comps=6)(torch.zeros(1, 45), torch.zeros(1, 10))
    with pytest.raises(ValueError, match="last dimension divisible by 3"):
        mirror_pose(np.zeros(4))


def test_open_model_is_memoised_and_read_only(right):
    assert load_hand_model() is right
    with pytest.raises(ValueError, match="read-only"):
        right.v_template[0, 0] = 1.0
    with pytest.raises(ValueError, match="side"):
        load_hand_model(None, "both")


@pytest.mark.parametrize("device", DEVICES)
def test_layer_follows_its_device(right, device):
    pose = torch.tensor(np.random.default_rng(8).normal(0, 0.4, (3, 45)), dtype=torch.float32)
    betas = torch.ones(3, 10)
    expected = HandLayer(right)(pose, betas).vertices
    got = HandLayer(right).to(device)(pose.to(device), betas.to(device)).vertices
    assert got.device.type == device
    torch.testing.assert_close(got.cpu(), expected, atol=1e-5, rtol=0)
