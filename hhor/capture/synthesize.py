"""The built-in synthetic HOD dataset: render one capture with full ground truth.

Output directory (``data/synthetic/<id>/``), laid out like a real capture plus ``gt/``::

    video.mp4            30 fps MPEG-4 video of the hand turning the object
    bg.png               photo of the empty background (own sensor-noise draw)
    gt_mesh.ply          object mesh in the hand-canonical frame (metres), with vertex colours
    gt/capture.npz       K (3,3); w2c (T,4,4) = hand pose canonical->camera; hand_R (T,3,3), hand_T (T,3);
                         hand_pose (45,) axis-angle, hand_betas (10,), flexion (5,3); object_to_hand (T,4,4)
                         (with slip), grasp_object_to_hand (4,4); keypoints_3d (T,21,3) camera frame;
                         keypoints_2d (T,21,2) px; keypoints_visible (T,21) bool; times_s (T,)
    gt/semantic.npz      labels (T,H,W) uint8: 0 background, 1 hand, 2 object, 3 forearm
    gt/contact_sheet.jpg frames with keypoints and semantic overlays
    gt/info.json         what was rendered, with which settings, and how long it took

With ``hand_mesh: webxr`` (the default) the rigged WebXR hand is rendered in the same grasp (same flexion table):
the copy packaged in ``hhor/data/hands/webxr-generic-hand`` (:data:`hhor.data.WEBXR_HAND_DIR`) when
``webxr_hand_dir`` is None, else ``<webxr_hand_dir>/<side>.glb``. The 2D/3D keypoints are then that hand's, while
``hand_pose`` is the hand model's pose for the same flexion table, so a tracker that fits the model meets a hand
shape it does not know. ``hand_mesh: own`` renders the hand model itself (the keypoints are then the model's).

Objects: ``scan:<name>`` (a real scan packaged in ``hhor/data/objects``), ``procedural:<recipe>`` or a mesh file
(see :func:`hhor.capture.objects.make_object`).

Files are written into a hidden sibling directory and moved into place only when all are complete.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np
import trimesh
from tqdm import tqdm

from hhor.camera import default_intrinsics, project, rigid
from hhor.capture.background import make_background
from hhor.capture.body import forearm_albedo, make_forearm, skin_albedo
from hhor.capture.grasp import ModelHand, PosableHand, make_grasp
from hhor.capture.objects import make_object, object_vertex_colors
from hhor.capture.render import Light, Part, Renderer, apply_sensor
from hhor.capture.trajectory import hand_trajectory, slip_transforms
from hhor.config import HandConfig, SynthesizeConfig
from hhor.hand.model import load_hand_model
from hhor.labels import FOREARM, HAND, OBJECT
from hhor.video import VideoWriter, write_image
from hhor.viz import draw_keypoints, image_grid, overlay_labels

KEYPOINT_DEPTH_TOLERANCE = 0.02  # a keypoint is visible if the first surface on its ray is hand within 2 cm


def _hand(cfg: SynthesizeConfig, hand_cfg: HandConfig, model_hand: ModelHand) -> PosableHand:
    if cfg.hand_mesh == "own":
        return model_hand
    from hhor.capture.webxr_hand import RiggedHand, default_hand_path

    path = default_hand_path(hand_cfg.render_side, cfg.webxr_hand_dir)
    if not path.is_file():
        where = "the packaged hand is missing: reinstall hhor" if cfg.webxr_hand_dir is None else "see synthesize.webxr_hand_dir"
        raise FileNotFoundError(f"synthesize.hand_mesh is 'webxr' but {path} does not exist ({where})")
    return RiggedHand.load(path, hand_cfg.render_side)


def _keypoint_visibility(renderer: Renderer, poses: list[np.ndarray], kp_cam: np.ndarray, uv: np.ndarray, size) -> np.ndarray:
    """(21,) bool: inside the image and the first surface hit on the ray to the keypoint is the hand, near it."""
    dist = np.linalg.norm(kp_cam, axis=1)
    t, part = renderer.first_hit(poses, np.zeros_like(kp_cam), kp_cam / dist[:, None])
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < size[0]) & (uv[:, 1] >= 0) & (uv[:, 1] < size[1]) & (kp_cam[:, 2] > 0)
    return inside & (part == 0) & (dist - t < KEYPOINT_DEPTH_TOLERANCE)


def synthesize_capture(source: str, out_dir: str | Path, cfg: SynthesizeConfig = SynthesizeConfig(), hand_cfg: HandConfig = HandConfig()) -> dict:
    """Render the capture of object ``source`` (``scan:<name>``, ``procedural:<recipe>`` or a mesh file) into ``out_dir``.

    Deterministic for ``cfg.seed``. Returns the ``gt/info.json`` contents.
    """
    start = time.perf_counter()
    out_dir = Path(out_dir)
    rng = np.random.default_rng(cfg.seed)
    asset = make_object(source, seed=cfg.seed, size=cfg.object_size)
    model = load_hand_model(hand_cfg.model_path, hand_cfg.render_side)  # hand.side auto renders a right hand
    model_hand = ModelHand(model)
    hand = _hand(cfg, hand_cfg, model_hand)
    grasp = make_grasp(hand, asset.mesh, seed=cfg.seed)

    n = int(round(cfg.duration_s * cfg.fps))
    times = np.arange(n) / cfg.fps
    hand_R, hand_T = hand_trajectory(times, cfg.duration_s, cfg.speed, cfg.hand_distance_m, cfg.seed)
    slip = slip_transforms(times, cfg.duration_s, cfg.slip_mm, cfg.slip_deg, cfg.seed)
    object_to_hand = grasp.object_to_hand[None] @ slip

    hand_mesh = trimesh.Trimesh(grasp.hand_vertices, hand.faces, process=False)
    parts = [
        Part(hand_mesh, skin_albedo, HAND, specular=0.15, roughness=0.6),
        Part(asset.mesh, asset.albedo, OBJECT, specular=asset.specular),
        Part(make_forearm(), forearm_albedo(), FOREARM, specular=0.08, roughness=0.7),
    ]
    K = default_intrinsics(cfg.width, cfg.height)
    light = Light(position=np.array([-0.35, -0.45, 0.05]), intensity=1.0, ambient=0.3, radius=0.03)
    background = make_background(K, cfg.width, cfg.height, light, seed=cfg.seed)
    renderer = Renderer(parts, K, cfg.width, cfg.height, light, background)

    tmp = out_dir.with_name(f".{out_dir.name}.partial")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "gt").mkdir(parents=True)
    write_image(tmp / "bg.png", apply_sensor(background.rgb, rng, cfg.noise_sigma))

    w2c = np.stack([rigid(R, t) for R, t in zip(hand_R, hand_T)])
    labels = np.zeros((n, cfg.height, cfg.width), np.uint8)
    kp_cam = grasp.keypoints[None] @ hand_R.transpose(0, 2, 1) + hand_T[:, None]
    kp_uv = project(kp_cam, K)
    kp_visible = np.zeros((n, 21), bool)
    sheet_at = set(np.linspace(0, n - 1, 8).round().astype(int).tolist())
    sheet = []
    with VideoWriter(tmp / "video.mp4", cfg.fps, cfg.width, cfg.height) as video:
        for i in tqdm(range(n), desc=f"render {out_dir.name}", unit="frame"):
            poses = [w2c[i], w2c[i] @ object_to_hand[i], w2c[i]]
            result = renderer.render(poses)
            frame = apply_sensor(result.rgb, rng, cfg.noise_sigma)
            video.write(frame)
            labels[i] = result.label
            kp_visible[i] = _keypoint_visibility(renderer, poses, kp_cam[i], kp_uv[i], (cfg.width, cfg.height))
            if i in sheet_at:
                sheet += [draw_keypoints(frame, kp_uv[i], kp_visible[i]), overlay_labels(frame, labels[i])]
    write_image(tmp / "gt" / "contact_sheet.jpg", image_grid(sheet, [f"t={times[i]:.1f}s {k}" for i in sorted(sheet_at) for k in ("keypoints", "semantics")]))

    gt_mesh = asset.mesh.copy()
    gt_mesh.apply_transform(grasp.object_to_hand)
    gt_mesh.visual = trimesh.visual.ColorVisuals(gt_mesh, vertex_colors=object_vertex_colors(asset))
    gt_mesh.export(tmp / "gt_mesh.ply")
    np.savez_compressed(tmp / "gt" / "semantic.npz", labels=labels)
    np.savez_compressed(
        tmp / "gt" / "capture.npz",
        K=K, w2c=w2c, hand_R=hand_R, hand_T=hand_T,
        hand_pose=model_hand.theta(grasp.flexion, grasp.spread), hand_betas=model_hand.betas, flexion=grasp.flexion,
        object_to_hand=object_to_hand, grasp_object_to_hand=grasp.object_to_hand,
        keypoints_3d=kp_cam, keypoints_2d=kp_uv, keypoints_visible=kp_visible, times_s=times,
    )
    info = {
        "source": source, "object": asset.name, "textured": asset.textured, "side": hand_cfg.render_side,
        "hand_mesh": cfg.hand_mesh, "hand_file": str(hand.path) if cfg.hand_mesh == "webxr" else None, "frames": n, "fps": cfg.fps, "width": cfg.width, "height": cfg.height,
        "speed": cfg.speed, "slip_mm": cfg.slip_mm, "slip_deg": cfg.slip_deg, "seed": cfg.seed,
        "object_extents_m": [round(float(e), 4) for e in asset.mesh.extents],
        "keypoint_visible_fraction": round(float(kp_visible.mean()), 3),
        "render_seconds": round(time.perf_counter() - start, 1),
    }
    (tmp / "gt" / "info.json").write_text(json.dumps(info, indent=1))
    out_dir.mkdir(parents=True, exist_ok=True)
    for item in sorted(tmp.iterdir(), key=lambda p: p.name == "video.mp4"):  # the video, which marks a capture, last
        target = out_dir / item.name
        if target.is_dir():
            shutil.rmtree(target)
        item.replace(target)
    tmp.rmdir()
    return info
