"""Pose refinement from perturbed GT cameras: median rotation / translation error before and after training.

    python bench/bench_neus_poses.py [--objects orange] [--variants vanilla camera] [--deg 3] [--mm 5] [--about camera|centre]
        [--trace 250] [--profile default] [--root data/realism/own] [--work results/bench_neus_poses] [--set key=value ...]

Each training frame's GT world-to-camera ``w2c`` is perturbed by a random rigid motion ``w2c' = Δ·w2c`` with a
rotation of exactly ``--deg`` degrees about a random axis and a translation of exactly ``--mm`` millimetres in a
random direction (camera frame, seeded); NeuS is trained on those cameras with GT semantic maps, and the refined
cameras (``cameras.npz``) are compared with the GT: rotation error ``∠(R_ref R_gtᵀ)`` (degrees) and camera-centre
error (mm), medians over the trained frames, without any alignment and after a similarity alignment to the GT cameras
(:func:`hhor.eval.hand.camera_errors`: the common drift of all cameras, which the images cannot see, removed).
The held-out frames (``neus.holdout_every``) are never trained on: their corrections are interpolated from their
neighbours', which cannot undo this bench's independent per-frame errors, so their median is printed apart.
``vanilla`` keeps the perturbed cameras (the "before" row). Prints object, variant, minutes, median rotation error (°),
median centre error (mm), both after the alignment, the held-out frames' median rotation error (°, aligned), the
rotation error's roll about the optical axis and its pan/tilt (°), the median image distance between the GT surface
projected by the refined and by the GT cameras (px), the image shift of the object's centre under the error's
rotation alone and under its translation alone (px; :func:`shift_by_part`), object Chamfer (mm).
``--trace N`` also prints the trained frames' median rotation error, roll and pan/tilt every N iterations (a fresh
training only), which tells a floor from a correction still under way.
"""

import json
import time
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from bench_neus_quality import neus_bench_parser, neus_config, object_part
from groundtruth_cameras import write_bench_cameras  # bench/ on sys.path, as for bench_neus_quality
from hhor.camera import project
from hhor.eval.geometry import bbox_diagonal, mesh_chamfer
from hhor.eval.hand import camera_errors
from hhor.frames import extract_frames
from hhor.hand.export import neus_cameras
from hhor.neus.data import holdout_mask
from hhor.neus.mesh import mesh_from_checkpoint
from hhor.neus.checkpoint import RESUME_FILE
from hhor.neus.stage import scene_trainer


def perturb(w2c: np.ndarray, deg: float, mm: float, seed: int = 0, centre: np.ndarray | None = None) -> np.ndarray:
    """``Δ_i · w2c_i`` (N, 4, 4) with rotations of ``deg`` degrees and translations of ``mm`` mm (random directions),
    in the camera frame; with ``centre`` (3,) instead the camera is moved rigidly by ``Δ_i`` with the rotation about
    that world point (an orbit: the error a misfitted hand pose gives), ``w2c_i · M_i⁻¹``."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(len(w2c), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    dirs = rng.normal(size=(len(w2c), 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    delta = np.tile(np.eye(4), (len(w2c), 1, 1))
    delta[:, :3, :3] = Rotation.from_rotvec(np.deg2rad(deg) * axes).as_matrix()
    delta[:, :3, 3] = 1e-3 * mm * dirs
    if centre is None:
        return delta @ w2c
    shift = np.eye(4)
    shift[:3, 3] = centre
    move = shift @ delta @ np.linalg.inv(shift)  # about the centre, then the translation
    return w2c @ np.linalg.inv(move)


def pose_errors(w2c: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame rotation error (degrees) and camera-centre error (metres) of ``w2c`` vs ``gt`` (N, 4, 4)."""
    rel = w2c[:, :3, :3] @ gt[:, :3, :3].transpose(0, 2, 1)
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    centre = lambda m: -np.einsum("nji,nj->ni", m[:, :3, :3], m[:, :3, 3])
    return np.rad2deg(np.arccos(cos)), np.linalg.norm(centre(w2c) - centre(gt), axis=1)


def roll_and_pan_tilt(w2c: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame error rotation ``R R_gtᵀ`` (camera frame) split into its roll about the optical axis and its
    pan/tilt (degrees, (N,) each): the rotation vector's z component and the norm of its x, y components."""
    rotvec = Rotation.from_matrix(w2c[:, :3, :3] @ gt[:, :3, :3].transpose(0, 2, 1)).as_rotvec()
    return np.rad2deg(np.abs(rotvec[:, 2])), np.rad2deg(np.linalg.norm(rotvec[:, :2], axis=1))


def reprojection_shift(K: np.ndarray, w2c: np.ndarray, gt: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Per-frame median image distance (px, (N,)) between ``points`` (P, 3) projected by ``w2c`` and by ``gt``."""
    pixels = lambda m: project(points[None] @ m[:, :3, :3].transpose(0, 2, 1) + m[:, None, :3, 3], K)  # (N, P, 2)
    return np.median(np.linalg.norm(pixels(w2c) - pixels(gt), axis=2), axis=1)


def shift_by_part(K: np.ndarray, w2c: np.ndarray, gt: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame image shift (px, (N,) each) of ``point`` (3,) under the rotation part alone and under the translation
    part alone of the pose error ``E = w2c · gt⁻¹`` (camera frame, ``x' = R_e x + t_e``). Near the optical axis a
    lateral translation and a pan/tilt move the point alike: when both are large and :func:`reprojection_shift` is
    small, the rotation compensates a translation the images cannot tell from it."""
    err = w2c @ np.linalg.inv(gt)
    rotation, translation = np.tile(np.eye(4), (len(w2c), 1, 1)), np.tile(np.eye(4), (len(w2c), 1, 1))
    rotation[:, :3, :3], translation[:, :3, 3] = err[:, :3, :3], err[:, :3, 3]
    return (reprojection_shift(K, rotation @ gt, gt, point[None]), reprojection_shift(K, translation @ gt, gt, point[None]))


def train_traced(frames: Path, cams: Path, semantics: Path, out: Path, variant: str, cfg, threads: int, gt_w2c: np.ndarray,
                 every: int) -> tuple[dict, list[dict]]:
    """Train ``variant`` like the ``train_neus`` rule (resuming; outputs written) and, with ``every`` > 0, record the
    trained frames' median rotation error, roll and pan/tilt (°) against ``gt_w2c`` (N, 4, 4) every ``every``
    iterations. Returns the training metrics and the trace rows."""
    saved = [out / name for name in ("checkpoint.pt", RESUME_FILE) if (out / name).is_file()]
    if every and saved:
        raise SystemExit(f"--trace needs a fresh training: {saved[0]} exists (delete {out} to trace)")
    trainer = scene_trainer(frames, cams, semantics, out, variant, cfg, threads)
    ids, trace = trainer.scene.train_ids, []
    total = trainer.total_iterations  # the pose polish's included
    stops = list(range(every, total, every)) + [total] if every else [total]
    for stop in stops:
        stats = trainer.train(iterations=stop)
        if every:
            w2c = trainer.refined_w2c()
            rot, _ = pose_errors(w2c[ids], gt_w2c[ids])
            roll, pan_tilt = roll_and_pan_tilt(w2c[ids], gt_w2c[ids])
            trace.append({"iteration": stop, "rot_deg_median": float(np.median(rot)), "roll_deg_median": float(np.median(roll)),
                          "pan_tilt_deg_median": float(np.median(pan_tilt))})
    return trainer.write_outputs(stats), trace


def main() -> None:
    ap = neus_bench_parser(__doc__, ["vanilla", "camera"], "results/bench_neus_poses")
    ap.add_argument("--deg", type=float, default=3.0)
    ap.add_argument("--mm", type=float, default=5.0)
    ap.add_argument("--about", choices=["camera", "centre"], default="camera",
                    help="rotate each camera about itself, or orbit it about the bounding sphere's centre")
    ap.add_argument("--trace", type=int, default=0, metavar="N", help="print the pose errors every N iterations (fresh trainings)")
    args = ap.parse_args()
    cfg = neus_config(args.profile, args.set)
    rows = []
    for obj in args.objects:
        capture, work = Path(args.root) / obj, Path(args.work) / args.profile / obj
        tag = f"{args.deg:g}deg_{args.mm:g}mm" + ("_orbit" if args.about == "centre" else "")
        frames, gt_cams, cams = work / "frames", work / "cameras_gt", work / f"cameras_perturbed_{tag}"
        if not (frames / "frames.json").is_file():
            extract_frames(capture, frames)
        if not (gt_cams / "cameras_sphere.npz").is_file():
            write_bench_cameras(capture, frames, gt_cams)
        gt = np.load(gt_cams / "cameras.npz")
        if not (cams / "cameras_sphere.npz").is_file():
            # same bounding sphere as the GT cameras: only the poses are perturbed
            sphere = np.load(gt_cams / "cameras_sphere.npz")["scale_mat_0"]
            centre, radius = sphere[:3, 3], sphere[0, 0]
            w2c = perturb(gt["w2c"], args.deg, args.mm, centre=centre if args.about == "centre" else None)
            cams.mkdir(parents=True, exist_ok=True)
            np.savez(cams / "cameras.npz", K=gt["K"], w2c=w2c)
            np.savez(cams / "cameras_sphere.npz", **neus_cameras(gt["K"], w2c, centre, radius))
        for variant in args.variants:
            out = work / f"{variant}_{tag}"
            w0 = time.perf_counter()
            metrics, trace = train_traced(frames, cams, capture / "gt" / "semantic.npz", out, variant, cfg, args.threads,
                                          gt["w2c"], args.trace)
            mesh = mesh_from_checkpoint(out / "checkpoint.pt", out / "mesh.ply", cfg, frames, capture / "gt" / "semantic.npz")
            wall = time.perf_counter() - w0
            refined = np.load(out / "cameras.npz")["w2c"]
            held_out = holdout_mask(len(refined), cfg.holdout_every)
            rot, pos = pose_errors(refined, gt["w2c"])
            rot_al, pos_al, _ = camera_errors(refined, gt["w2c"])  # after a similarity alignment (the common drift removed)
            gt_mesh = trimesh.load(capture / "gt_mesh.ply", process=False)
            roll, pan_tilt = roll_and_pan_tilt(refined, gt["w2c"])
            surface = trimesh.sample.sample_surface(gt_mesh, 500, seed=0)[0]
            shift = reprojection_shift(gt["K"], refined, gt["w2c"], surface)
            by_rotation, by_translation = shift_by_part(gt["K"], refined, gt["w2c"], gt_mesh.vertices.mean(0))
            median = lambda x: float(np.median(x[~held_out]))  # over the trained frames
            part = object_part(mesh)
            cd = mesh_chamfer(part, gt_mesh, 50_000) if len(part.faces) else float("nan")
            row = {"object": obj, "variant": variant, "minutes": wall / 60, "rot_deg_median": median(rot),
                   "centre_mm_median": 1e3 * median(pos), "rot_deg_median_aligned": median(rot_al),
                   "centre_mm_median_aligned": median(pos_al), "rot_deg_median_held_out": float(np.median(rot_al[held_out])),
                   "roll_deg_median": median(roll), "pan_tilt_deg_median": median(pan_tilt), "object_shift_px_median": median(shift),
                   "shift_rotation_px_median": median(by_rotation), "shift_translation_px_median": median(by_translation),
                   "chamfer_mm": 1e3 * cd, "pct_diag": 100 * cd / bbox_diagonal(gt_mesh),
                   "holdout_psnr_object": metrics["holdout_psnr_object"], "trace": trace}
            (out / "poses.json").write_text(json.dumps(row, indent=1))
            rows.append(row)
    print(f"profile {args.profile}  perturbation {args.deg:g} deg / {args.mm:g} mm about the {args.about}  overrides {' '.join(args.set) or '-'}")
    print(f"{'object':14s} {'variant':10s} {'min':>6s} {'rot ° med':>10s} {'pos mm med':>11s} {'aligned °':>10s} {'aligned mm':>11s} "
          f"{'held-out °':>10s} {'roll °':>7s} {'pan/tilt °':>10s} {'obj px':>7s} {'rot px':>7s} {'trans px':>8s} {'CD mm':>7s} {'% diag':>7s}")
    for r in rows:
        print(f"{r['object']:14s} {r['variant']:10s} {r['minutes']:6.1f} {r['rot_deg_median']:10.2f} {r['centre_mm_median']:11.2f} "
              f"{r['rot_deg_median_aligned']:10.2f} {r['centre_mm_median_aligned']:11.2f} {r['rot_deg_median_held_out']:10.2f} "
              f"{r['roll_deg_median']:7.2f} {r['pan_tilt_deg_median']:10.2f} {r['object_shift_px_median']:7.2f} "
              f"{r['shift_rotation_px_median']:7.2f} {r['shift_translation_px_median']:8.2f} {r['chamfer_mm']:7.2f} {r['pct_diag']:7.2f}")
    for r in rows:
        if r["trace"]:
            print(f"\n{r['object']} {r['variant']}: trained frames' median errors (°) during training")
            print(f"{'iteration':>9s} {'rot °':>6s} {'roll °':>7s} {'pan/tilt °':>10s}")
            for t in r["trace"]:
                print(f"{t['iteration']:9d} {t['rot_deg_median']:6.2f} {t['roll_deg_median']:7.2f} {t['pan_tilt_deg_median']:10.2f}")


if __name__ == "__main__":
    main()
