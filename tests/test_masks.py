"""Semantic maps: background differencing, hand rasteriser, forearm cut, IoU metric, the make_masks stage."""

import dataclasses
import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from hhor.camera import default_intrinsics, pixel_rays, project
from hhor.capture.groundtruth import load_semantic_at_frames
from hhor.capture.synthesize import synthesize_capture
from hhor.config import MasksConfig, SynthesizeConfig, load_config, stage_config
from hhor.eval.masks import iou, mask_ious, score_masks
from hhor.frames import extract_frames
from hhor.hand.model import load_hand_model
from hhor.masks.foreground import BackgroundModel, check_background, foreground_mask
from hhor.masks.io import ground_truth_hand, load_labels, make_masks
from hhor.masks.rasterize import rasterize_mesh
from hhor.masks.colour import ColourModel
from hhor.labels import BACKGROUND, HAND, OBJECT
from hhor.masks.semantic import _grabcut, make_semantic_maps
from hhor.masks.wrist import forearm_region, hand_side_faces, wrist_edge_vertices, wrist_plane

from test_config import ROOT

TINY = dataclasses.replace(SynthesizeConfig(), width=160, height=120, duration_s=0.5)
H, W = 120, 160


def _scene(seed=0):
    """A smooth textured background (H, W, 3) uint8."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:H, :W] / 40.0
    base = np.stack([0.75 + 0.1 * np.sin(xx + c) * np.cos(yy - c) for c in range(3)], -1)
    return np.clip(255 * base + rng.normal(0, 6, (H, W, 3)), 0, 255).astype(np.uint8)


def test_foreground_finds_the_pasted_shape_and_ignores_a_soft_shadow():
    rng = np.random.default_rng(1)
    bg = _scene()
    yy, xx = np.mgrid[:H, :W]
    shape = ((xx - 50) / 22.0) ** 2 + ((yy - 55) / 30.0) ** 2 < 1
    shadow = np.clip(1.2 - np.hypot(xx - 120, yy - 85) / 18.0, 0, 1)  # soft edge
    frame = bg * (1 - 0.45 * shadow[..., None])
    frame[shape] = [150, 110, 160]
    frame = np.clip(frame + rng.normal(0, 3, frame.shape), 0, 255).astype(np.uint8)
    mask = foreground_mask(frame, BackgroundModel(bg, MasksConfig()))
    assert iou(mask, shape) > 0.95
    assert mask[shadow > 0.2].mean() < 0.02


def test_mismatched_background_is_an_error():
    bg = _scene()
    frames = np.stack([_scene(1)] * 3)
    with pytest.raises(ValueError, match=r"bg\.png is 80x60 but the frames clip/images are 160x120"):
        check_background(frames, bg[::2, ::2], MasksConfig(), "clip/images", "bg.png")
    other = np.roll(255 - bg, 40, axis=1)  # another scene of the same size
    with pytest.raises(ValueError, match=r"bg\.png does not match the frames clip/images"):
        check_background(np.stack([other] * 3), bg, MasksConfig(), "clip/images", "bg.png")
    check_background(np.stack([bg] * 3), bg, MasksConfig(), "clip/images", "bg.png")


@pytest.fixture(scope="module")
def hand():
    model = load_hand_model(None, "right")
    R = Rotation.from_euler("xyz", [170, 20, 10], degrees=True).as_matrix()
    return model, R, np.array([0.0, 0.0, 0.45])


def test_rasteriser_matches_ray_casting(hand):
    model, R, T = hand
    K = default_intrinsics(W, H)
    fv = model.v_template[model.f]
    palm_faces = np.cross(fv[:, 1] - fv[:, 0], fv[:, 2] - fv[:, 0])[:, 2] > 0
    uv = np.stack(np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5), -1).reshape(-1, 2)
    rays = pixel_rays(K, uv)
    flip = Rotation.from_euler("y", 180, degrees=True).as_matrix()
    # Palm towards the camera, then away (its thin-finger silhouette loses more to the 50 % coverage rule).
    for turn, palm_share, silhouette in [(np.eye(3), (0.9, 1.0), 0.97), (flip, (0.0, 0.1), 0.95)]:
        cam = model.v_template @ (turn @ R).T + T
        mask, palm = rasterize_mesh(cam, model.f, K, H, W, palm_faces)
        first = trimesh.Trimesh(cam, model.f, process=False).ray.intersects_first(np.zeros_like(rays), rays).reshape(H, W)
        hits = first >= 0
        assert hits.sum() > 500 and iou(mask, hits) > silhouette
        # The nearest face decides which side a pixel sees.
        hit_palm = hits & palm_faces[np.maximum(first, 0)]
        assert palm_share[0] <= hit_palm.sum() / hits.sum() <= palm_share[1]
        assert np.mean(palm[hits] == hit_palm[hits]) > 0.97
    assert not rasterize_mesh(cam, model.f, K, H, W)[1].any()


def test_grabcut_moves_the_hand_object_border_to_the_colour_edge():
    rng = np.random.default_rng(2)
    yy, xx = np.mgrid[:H, :W]
    body = np.hypot(xx - 80, yy - 60) < 45
    skin = xx < 70
    frame = np.where(skin[..., None], [200, 150, 120], [90, 120, 200]) * body[..., None] + 128 * ~body[..., None]
    frame = frame + rng.normal(0, 8, (H, W, 3))
    frame = np.clip(frame, 0, 255).astype(np.uint8)
    for guess in (55, 90):  # the border of score > 0 (prior and colour) is 15 / 20 px off the colour edge at 70
        score = np.select([xx < 40, xx < guess, xx < 110], [3.0, 0.5, -0.5], -3.0)
        hand = _grabcut(frame, body, score, 2)
        assert not (hand & ~body).any() and iou(hand, body & skin) > 0.95


def test_forearm_region_is_the_arm_side_of_the_wrist_line(hand):
    model, R, T = hand
    K = default_intrinsics(W, H)
    ids = wrist_edge_vertices(model)
    plane = wrist_plane(model.v_template, ids)
    assert abs(plane.axis @ [0, -1, 0]) > 0.95 and np.all(np.abs(model.v_template[ids, 1]) < 0.008)
    region = forearm_region(plane, R, T, K, H, W, MasksConfig())
    # The wrist line through the projected wrist-edge vertices; the fingertips are on the other side.
    ring = project(model.v_template[ids] @ R.T + T, K)
    centre = ring.mean(0)
    direction = np.linalg.svd(ring - centre)[2][0]
    normal = np.array([-direction[1], direction[0]])
    tips = project(model.v_template[model.tip_vertex_ids] @ R.T + T, K)
    normal *= -np.sign(((tips - centre) @ normal).mean())  # normal points to the arm
    yy, xx = np.mgrid[:H, :W]
    side = (np.stack([xx + 0.5, yy + 0.5], -1) - centre) @ normal
    assert region.sum() > 200
    assert np.mean(side[region] > -2) > 0.99  # nothing of the region on the hand's side
    elbow = project((plane.centre + 0.2 * plane.axis) @ R.T + T, K)
    assert region[int(elbow[1]), int(elbow[0])] if 0 <= elbow[0] < W and 0 <= elbow[1] < H else True


def test_iou_matches_an_independent_computation():
    rng = np.random.default_rng(3)
    labels = rng.integers(0, 3, (4, 20, 30)).astype(np.uint8)
    gt = rng.integers(0, 4, (4, 20, 30)).astype(np.uint8)
    fg = rng.random((4, 20, 30)) > 0.5
    out = mask_ious(labels, fg, gt)
    flat = lambda m: {i for i, v in enumerate(m.ravel()) if v}  # noqa: E731
    jaccard = lambda a, b: len(flat(a) & flat(b)) / len(flat(a) | flat(b))  # noqa: E731
    gt_bg_forearm = np.where(gt == 3, 0, gt)
    assert out["foreground"] == pytest.approx(jaccard(fg, gt > 0))
    for name, c in [("background", 0), ("hand", 1), ("object", 2)]:
        assert out[name] == pytest.approx(jaccard(labels == c, gt_bg_forearm == c))
    assert iou(np.zeros(3, bool), np.zeros(3, bool)) == 1.0


def test_shipped_config_matches_masks_defaults():
    assert stage_config(load_config(ROOT / "config" / "config.yaml"), "masks") == MasksConfig()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("masks")
    synthesize_capture("procedural:orange", root / "capture", TINY)
    extract_frames(root / "capture", root / "frames")
    return root


def _fit_file(path, fit):
    np.savez(path, **fit)
    return path


def test_make_masks_end_to_end_on_a_tiny_capture(tiny):
    meta = json.loads((tiny / "frames" / "frames.json").read_text())
    fit = ground_truth_hand(tiny / "capture", meta["source_indices"])
    make_masks(tiny / "frames", tiny / "masks", fit_path=_fit_file(tiny / "fit.npz", fit))
    metrics = score_masks(tiny / "masks", tiny / "frames", tiny / "capture" / "gt" / "semantic.npz", tiny / "fit.npz")
    assert not (tiny / "masks" / "metrics.json").exists()  # the stage does not score itself
    labels = load_labels(tiny / "masks")
    assert labels.shape == (len(meta["source_indices"]), H, W) and set(np.unique(labels)) <= {0, 1, 2, 3}
    gt = load_semantic_at_frames(tiny / "capture" / "gt" / "semantic.npz", meta["source_indices"])
    assert (gt == 3).any() and iou(labels == 3, gt == 3) > 0.5  # the forearm apart, not background
    assert (tiny / "masks" / "overlay.jpg").is_file() and not (tiny / "masks.partial").exists()
    # 160x120 is far below the 640x480 the defaults are tuned for (bench/bench_masks.py): loose bounds.
    assert metrics["foreground"] > 0.8 and metrics["hand"] > 0.6 and metrics["object"] > 0.25, metrics

    # A tracked hand is a few mm / degrees off: the colour model and the soft prior keep the maps close.
    rng = np.random.default_rng(0)
    turn = Rotation.from_rotvec(rng.normal(0, np.deg2rad(2), (len(fit["R"]), 3))).as_matrix()
    off = {**fit, "R": turn @ fit["R"], "T": fit["T"] + rng.normal(0, 0.003, fit["T"].shape)}
    make_masks(tiny / "frames", tiny / "masks_off", fit_path=_fit_file(tiny / "fit_off.npz", off))
    perturbed = score_masks(tiny / "masks_off", tiny / "frames", tiny / "capture" / "gt" / "semantic.npz")
    assert perturbed["hand"] > metrics["hand"] - 0.1 and perturbed["object"] > metrics["object"] - 0.15, perturbed


def test_frames_without_a_tracked_hand_are_split_by_colour(tiny):
    """Unobserved frames have no hand prior: the skin-colour model alone finds the hand (it used to be all object)."""
    meta = json.loads((tiny / "frames" / "frames.json").read_text())
    fit = ground_truth_hand(tiny / "capture", meta["source_indices"])
    observed = np.arange(len(fit["R"])) % 2 == 1
    make_masks(tiny / "frames", tiny / "masks_unobs", fit_path=_fit_file(tiny / "fit_unobs.npz", {**fit, "observed": observed}))
    metrics = score_masks(tiny / "masks_unobs", tiny / "frames", tiny / "capture" / "gt" / "semantic.npz", tiny / "fit_unobs.npz")
    assert metrics["observed"]["frames"] == observed.sum()
    labels = load_labels(tiny / "masks_unobs")
    gt = load_semantic_at_frames(tiny / "capture" / "gt" / "semantic.npz", meta["source_indices"])
    assert iou(labels[~observed] == 1, gt[~observed] == 1) > 0.2


def test_groundtruth_source_copies_the_rendered_labels(tiny):
    cfg = dataclasses.replace(MasksConfig(), source="groundtruth")
    make_masks(tiny / "frames", tiny / "masks_gt", cfg, semantic=tiny / "capture" / "gt" / "semantic.npz")
    metrics = score_masks(tiny / "masks_gt", tiny / "frames", tiny / "capture" / "gt" / "semantic.npz")
    assert all(v == 1.0 for v in metrics.values()) and "observed" not in metrics
    meta = json.loads((tiny / "frames" / "frames.json").read_text())
    gt = load_semantic_at_frames(tiny / "capture" / "gt" / "semantic.npz", meta["source_indices"])
    assert np.array_equal(load_labels(tiny / "masks_gt"), gt)  # forearm (3) included
    with pytest.raises(ValueError, match="needs the hand fit"):
        make_masks(tiny / "frames", tiny / "masks_x")
    with pytest.raises(ValueError, match="needs a synthetic capture's gt/semantic.npz"):
        make_masks(tiny / "frames", tiny / "masks_x", cfg)


def test_colour_model_scores_shaded_skin_like_lit_skin():
    """Chromaticity cells: a colour at 55 % brightness (the hand's shaded side) scores like its lit self."""
    rng = np.random.default_rng(4)
    noisy = lambda rgb, n: np.clip(np.array(rgb) + rng.normal(0, 5, (n, 3)), 0, 255).astype(np.uint8)  # noqa: E731
    skin, green, white = [205, 150, 120], [90, 160, 80], [225, 225, 220]
    cfg = MasksConfig()
    model = ColourModel(noisy(skin, 4000), np.concatenate([noisy(green, 2000), noisy(white, 2000)]), cfg.colour_bins, cfg.brightness_bins)
    shade = lambda rgb: (0.55 * np.array(rgb)).round().astype(np.uint8)  # noqa: E731
    assert model.llr(np.array([skin, shade(skin)], np.uint8)).min() > 2
    assert model.llr(np.array([green, shade(green), white, shade(white)], np.uint8)).max() < -2
    with pytest.raises(ValueError, match="colour_bins"):
        ColourModel(noisy(skin, 10), noisy(green, 10), 1, cfg.brightness_bins)


def test_object_in_front_of_the_forearm_stays_object(hand):
    """The forearm region is cut, but foreground of a clear object colour there, touching the rest, is object."""
    model, R, T = hand
    K = default_intrinsics(W, H)
    ids = wrist_edge_vertices(model)
    plane = wrist_plane(model.v_template, ids)
    prior = rasterize_mesh(model.v_template @ R.T + T, hand_side_faces(model.v_template, model.f, plane), K, H, W)[0]
    arm = forearm_region(plane, R, T, K, H, W, MasksConfig()) & ~prior
    rng = np.random.default_rng(5)
    bg = _scene()
    frame = bg.copy()
    frame[prior | arm] = [205, 150, 120]
    yy, xx = np.mgrid[:H, :W]
    wrist = project(plane.centre @ R.T + T, K)
    disk = np.hypot(xx + 0.5 - wrist[0], yy + 0.5 - wrist[1]) < 24  # over the wrist: hand, forearm region and beside
    frame[disk] = [60, 110, 200]
    frames = np.clip(np.stack([frame] * 3) + rng.normal(0, 3, (3, H, W, 3)), 0, 255).astype(np.uint8)
    n = len(frames)
    maps = make_semantic_maps(frames, bg, K, np.stack([R] * n), np.stack([T] * n), model.v_template, model.f, ids)
    assert (disk & arm).sum() > 50 and (arm & ~disk).sum() > 200
    assert np.mean(maps.labels[:, disk & arm] == OBJECT) > 0.9
    assert np.mean(maps.labels[:, arm & ~disk] == BACKGROUND) > 0.9
    assert np.mean(maps.labels[:, prior & ~disk][maps.foreground[:, prior & ~disk]] == HAND) > 0.9
