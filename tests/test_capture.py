"""Synthetic capture generator: trajectory, slip, grasp, and the consistency of the rendered ground truth."""

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from hhor.camera import project, transform_points
import hhor
from hhor.capture.grasp import ModelHand, _SignedDistance, make_grasp
from hhor.capture.objects import make_object
from hhor.capture.synthesize import synthesize_capture
from hhor.capture.trajectory import hand_trajectory, slip_transforms
from hhor.config import SynthesizeConfig
from hhor.data import WEBXR_HAND_DIR
from hhor.hand.model import HandLayer, load_hand_model

# The own hand model: these captures' keypoints are the model's, which test_ground_truth_is_consistent checks.
TINY = dataclasses.replace(SynthesizeConfig(), width=160, height=120, duration_s=0.5, hand_mesh="own")


def test_trajectory_is_rigid_and_shows_every_side():
    times = np.arange(300) / 30.0
    R, t = hand_trajectory(times, 10.0, speed=1.0)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    palm_z = R[:, 2, 2]  # camera-z of the palm normal: -1 palm faces the camera, +1 back faces it
    assert palm_z.min() < -0.8 and palm_z.max() > 0.8
    side_x = R[:, 0, 0]
    assert side_x.min() < -0.6 and side_x.max() > 0.6  # both edges of the hand turn towards the camera
    assert np.all(np.abs(t[:, 2] - 0.45) < 0.03)


def test_speed_scales_the_angular_velocity():
    times = np.arange(60) / 30.0

    def step_angles(speed):
        R, _ = hand_trajectory(times, 10.0, speed=speed)
        return Rotation.from_matrix(R[1:] @ R[:-1].transpose(0, 2, 1)).magnitude()

    slow, normal, fast = (np.median(step_angles(s)) for s in (0.5, 1.0, 2.0))
    assert normal == pytest.approx(2 * slow, rel=0.25) and fast == pytest.approx(2 * normal, rel=0.25)


def test_slip_amplitude_and_zero_slip():
    times = np.arange(300) / 30.0
    np.testing.assert_allclose(slip_transforms(times, 10.0, 0.0, 0.0), np.broadcast_to(np.eye(4), (300, 4, 4)), atol=1e-15)
    T = slip_transforms(times, 10.0, 2.0, 2.0, seed=3)
    shift = np.linalg.norm(T[:, :3, 3], axis=1)
    angle = np.rad2deg(Rotation.from_matrix(T[:, :3, :3]).magnitude())
    assert 0.8e-3 < shift.max() <= 2e-3 + 1e-9 and 0.8 < angle.max() <= 2.0 + 1e-9
    assert np.abs(np.diff(T[:, :3, 3], axis=0)).max() < 2e-4  # smooth: < 0.2 mm per frame
    # about the grasp: zero mean over the clip, so gt_mesh.ply (the grasp pose) is where the object sits on average
    assert np.abs(T[:, :3, 3].mean(0)).max() < 1e-12 and np.abs(Rotation.from_matrix(T[:, :3, :3]).as_rotvec().mean(0)).max() < 1e-12


@pytest.fixture(scope="module")
def model_hand():
    return ModelHand(load_hand_model(None, "right"))


@pytest.mark.parametrize("recipe", ["orange", "bottle", "card"])
def test_grasp_touches_without_penetrating(model_hand, recipe):
    asset = make_object(f"procedural:{recipe}")
    grasp = make_grasp(model_hand, asset.mesh, seed=0)
    verts_obj = transform_points(np.linalg.inv(grasp.object_to_hand), grasp.hand_vertices)
    sd = _SignedDistance(asset.mesh)(verts_obj)
    assert sd.min() > 0.0, "a hand vertex is inside the object"
    verts, _ = model_hand.pose(grasp.flexion, grasp.spread)
    np.testing.assert_allclose(verts, grasp.hand_vertices)
    touching = sum(sd[_finger_vertices(model_hand, f)].min() < 0.006 for f in range(5))
    assert touching >= 3, f"only {touching} digits touch the {recipe}"
    assert grasp.object_to_hand[2, 3] > 0.0  # held on the palm side


def _finger_vertices(hand, finger):
    flex = np.zeros((5, 3))
    rest, _ = hand.pose(flex)
    flex[finger] = 0.5
    moved, _ = hand.pose(flex)
    return np.linalg.norm(moved - rest, axis=1) > 1e-6


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    out = tmp_path_factory.mktemp("cap") / "duck"
    info = synthesize_capture("procedural:rubber_duck", out, TINY)
    return out, info


def test_capture_files_and_info(capture):
    out, info = capture
    for name in ["video.mp4", "bg.png", "gt_mesh.ply", "gt/capture.npz", "gt/semantic.npz", "gt/contact_sheet.jpg", "gt/info.json"]:
        assert (out / name).is_file(), name
    assert info == json.loads((out / "gt" / "info.json").read_text())
    assert info["frames"] == 15 and not list(out.parent.glob(".*partial*"))
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    assert cap.get(cv2.CAP_PROP_FRAME_COUNT) == 15 and cap.get(cv2.CAP_PROP_FPS) == 30
    assert cv2.imread(str(out / "bg.png")).shape == (120, 160, 3)


def test_ground_truth_is_consistent(capture):
    out, _ = capture
    gt = np.load(out / "gt" / "capture.npz")
    labels = np.load(out / "gt" / "semantic.npz")["labels"]
    K, w2c = gt["K"], gt["w2c"]
    np.testing.assert_allclose(K, [[144, 0, 80], [0, 144, 60], [0, 0, 1]])
    np.testing.assert_allclose(gt["keypoints_2d"], project(gt["keypoints_3d"], K), atol=1e-9)
    np.testing.assert_allclose(w2c[:, :3, :3], gt["hand_R"]) and np.testing.assert_allclose(w2c[:, :3, 3], gt["hand_T"])
    # Keypoints come from the hand model posed with the stored theta and betas, moved by the stored R, T.
    layer = HandLayer(load_hand_model(None, "right"))
    with torch.no_grad():
        kp = layer(torch.tensor(gt["hand_pose"])[None], torch.tensor(gt["hand_betas"])[None]).keypoints[0].double().numpy()
    np.testing.assert_allclose(gt["keypoints_3d"], kp @ gt["hand_R"].transpose(0, 2, 1) + gt["hand_T"][:, None], atol=1e-5)
    # Visible keypoints fall on hand pixels.
    uv = np.round(gt["keypoints_2d"] - 0.5).astype(int)
    vis = gt["keypoints_visible"]
    inside = (uv[..., 0] >= 0) & (uv[..., 0] < 160) & (uv[..., 1] >= 0) & (uv[..., 1] < 120)
    assert not np.any(vis & ~inside)
    t_idx, k_idx = np.nonzero(vis)
    window = [labels[t, max(v - 1, 0) : v + 2, max(u - 1, 0) : u + 2] for t, u, v in zip(t_idx, uv[vis][:, 0], uv[vis][:, 1])]
    assert np.mean([np.any(w == 1) for w in window]) > 0.95
    # Object pixels lie inside the projection of the GT mesh moved by the per-frame object-to-hand transform.
    mesh = trimesh.load(out / "gt_mesh.ply")
    grasp_inv = np.linalg.inv(gt["grasp_object_to_hand"])
    for t in range(0, 15, 7):
        pts = transform_points(w2c[t] @ gt["object_to_hand"][t] @ grasp_inv, np.asarray(mesh.vertices))
        hull = cv2.convexHull(np.round(project(pts, K) - 0.5).astype(np.int32))
        mask = np.zeros((120, 160), np.uint8)
        cv2.fillConvexPoly(mask, hull, 1)
        obj = labels[t] == 2
        assert obj.sum() > 20 and (mask[obj] == 1).mean() > 0.99
    assert set(np.unique(labels)) == {0, 1, 2, 3}


def test_capture_is_deterministic(capture, tmp_path):
    out, _ = capture
    again = tmp_path / "duck"
    synthesize_capture("procedural:rubber_duck", again, TINY)
    for name in ["capture.npz", "semantic.npz"]:
        a, b = np.load(out / "gt" / name), np.load(again / "gt" / name)
        for key in a.files:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    np.testing.assert_array_equal(cv2.imread(str(out / "bg.png")), cv2.imread(str(again / "bg.png")))
    other = tmp_path / "duck2"
    synthesize_capture("procedural:rubber_duck", other, dataclasses.replace(TINY, seed=1))
    assert not np.allclose(np.load(other / "gt" / "capture.npz")["w2c"], np.load(out / "gt" / "capture.npz")["w2c"])


def test_default_capture_is_a_packaged_scan_held_by_the_packaged_webxr_hand(tmp_path, monkeypatch):
    """The defaults render the WebXR hand shipped in hhor/data (not the tracker's model) holding a packaged scan,
    with no ../shared and from any working directory."""
    assert SynthesizeConfig().hand_mesh == "webxr" and SynthesizeConfig().webxr_hand_dir is None
    monkeypatch.chdir(tmp_path)
    cfg = dataclasses.replace(SynthesizeConfig(), width=160, height=120, duration_s=0.2)
    info = synthesize_capture("scan:ycb_017_orange", tmp_path / "o", cfg)
    package = Path(hhor.__file__).resolve().parent
    assert info["hand_mesh"] == "webxr" and Path(info["hand_file"]) == WEBXR_HAND_DIR / "right.glb"
    assert Path(info["hand_file"]).resolve().is_relative_to(package / "data")
    assert info["source"] == "scan:ycb_017_orange" and info["object"] == "ycb_017_orange" and info["textured"]
    labels = np.load(tmp_path / "o" / "gt" / "semantic.npz")["labels"]
    assert (labels == 1).sum() > 100 and (labels == 2).sum() > 100
    # The keypoints are the rendered WebXR hand's: the visible ones fall on hand pixels.
    gt = np.load(tmp_path / "o" / "gt" / "capture.npz")
    vis = gt["keypoints_visible"]
    uv = np.round(gt["keypoints_2d"][vis] - 0.5).astype(int)
    t = np.nonzero(vis)[0]
    assert vis.sum() > 20
    near = [np.any(labels[i, max(v - 1, 0) : v + 2, max(u - 1, 0) : u + 2] == 1) for i, (u, v) in zip(t, uv)]
    assert np.mean(near) > 0.95
    # ... and not the hand model's (which the stored hand_pose poses): a different hand shape.
    layer = HandLayer(load_hand_model(None, "right"))
    with torch.no_grad():
        kp = layer(torch.tensor(gt["hand_pose"])[None], torch.tensor(gt["hand_betas"])[None]).keypoints[0].double().numpy()
    model_kp = kp @ gt["hand_R"].transpose(0, 2, 1) + gt["hand_T"][:, None]
    assert np.linalg.norm(gt["keypoints_3d"] - model_kp, axis=2).mean() > 0.003


def test_webxr_hand_from_another_folder(tmp_path):
    folder = tmp_path / "hand"
    folder.mkdir()
    (folder / "right.glb").write_bytes((WEBXR_HAND_DIR / "right.glb").read_bytes())
    cfg = dataclasses.replace(TINY, hand_mesh="webxr", webxr_hand_dir=str(folder), duration_s=0.1)
    info = synthesize_capture("procedural:orange", tmp_path / "o", cfg)
    assert info["hand_file"] == str(folder / "right.glb") and info["frames"] == 3


def test_bad_sources_are_named(tmp_path):
    with pytest.raises(ValueError, match="nonexistent_recipe"):
        synthesize_capture("procedural:nonexistent_recipe", tmp_path / "x", TINY)
    with pytest.raises(FileNotFoundError, match="webxr"):
        synthesize_capture("procedural:orange", tmp_path / "x", dataclasses.replace(TINY, hand_mesh="webxr", webxr_hand_dir=str(tmp_path)))
    with pytest.raises(ValueError, match="no packaged scan 'nothing'"):
        synthesize_capture("scan:nothing", tmp_path / "x", TINY)
    assert not (tmp_path / "x").exists()
