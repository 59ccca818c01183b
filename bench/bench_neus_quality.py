"""Object Chamfer and held-out PSNR of NeuS trained with GT cameras and GT semantic maps, per object and variant.

    python bench/bench_neus_quality.py [--objects orange bottle] [--variants ours] [--profile default]
        [--root data/realism/own] [--work results/bench_neus_quality] [--set key=value ...]
        [--tracked results/bench_hand/own] [--true-slip] [--seeds 0 1 2]

For each object of ``--root`` (a synthetic capture with ``gt/`` and ``gt_mesh.ply``): extract frames, write the
GT cameras, train the variant with the ``neus`` budget of ``--profile`` (config/config.yaml + the profile, then
``--set`` overrides), extract the mesh, keep the faces whose three vertices are labelled object (2), and compare with
``gt_mesh.ply`` (the object at its grasp pose, hand-canonical frame, metres) by :func:`hhor.eval.geometry.mesh_chamfer`
— symmetric, unsquared, both directions averaged, area-uniform surface samples each to the other mesh's
surface, no ICP, no scaling — and by the
``evaluate`` rule's metric (:func:`hhor.eval.evaluate.score_meshes`: GT-bbox normalisation, multi-start rigid ICP).
The pipeline's object mesh — ``split_mesh`` then ``fill_mesh`` with config.yaml's ``post`` section — is scored too,
canonical (no ICP) and after ICP, as the ``evaluate`` rule scores ``object_filled.ply``: the Poisson fill closes
the surface the hand covered, which the bare object part lacks.
``--tracked DIR`` trains on the tracked cameras ``DIR/<obj>/hand/cameras.npz`` and the frames ``DIR/<obj>/frames``
of ``bench/bench_hand_fit.py`` instead of the GT cameras: their world frame is the fitted hand's, so only the ICP
columns are meaningful. ``--masks DIR`` trains on the semantic maps ``DIR/<obj>/labels`` (``make_masks`` outputs)
instead of the GT maps; the object PSNR is then taken over their object pixels.
``--true-slip`` (``deformation`` / ``ours`` with ``deformation_model=object_rigid``) starts the object's per-frame
twists at the capture's true slip (:func:`true_slip_twists`); with ``--set pose_lr=0.0 fix_gauge=false`` they stay
there and the cameras stay the GT ones: what a perfect slip model would gain, against the same run without the flag
(twists frozen at zero). Its work directories end in ``_true_slip``.
Prints: object, variant, minutes (training + meshing, wall), CPU minutes, Chamfer (mm), % of the GT bbox diagonal,
the same after ICP, the filled object's % canonical and after ICP, held-out PSNR on the object+hand mask and on the object mask,
and the median rotation (°) and centre (mm) errors of the input and of the refined cameras over the trained frames
against the GT cameras, after a similarity alignment (``--tracked``: how far the camera step corrects the tracking), and
their median surface misfit (px, ``cam px in/out``; :func:`hhor.eval.hand.surface_misfit`): how far apart the cameras put the
GT surface in the images, once the best similarity is taken out. The ``camera`` vs ``deformation`` rows on a capture
with slip (the default captures have 2 mm / 2°) are the deformation-field experiment. Work directories are reused: a training goes on from its ``resume.pt`` or
``checkpoint.pt``, and a finished one of other ``--set`` settings stops with an error (use another ``--work``).
A run with ``neus.seed`` s > 0 (``--set seed=s`` or ``--seeds``) works in ``<variant>_seed<s>``.
``--seeds`` trains every object and variant once per ``neus.seed`` (network init, ray draws) and then prints, per
variant, the mean over the objects for each seed and their mean and standard deviation over the seeds: one
training's result differs from another seed's by about as much as many of the changes measured in docs/results/neus.md.
"""

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import trimesh
import yaml
from scipy.spatial.transform import Rotation

from groundtruth_cameras import write_bench_cameras  # bench/ on sys.path, as for bench_neus_quality
from hhor.capture.groundtruth import at_frames, load_ground_truth
from hhor.config import EvalConfig, NeusConfig, PostConfig, section
from hhor.eval.evaluate import score_meshes
from hhor.eval.geometry import bbox_diagonal, mesh_chamfer, sample_points
from hhor.eval.hand import camera_errors, surface_misfit
from hhor.frames import extract_frames
from hhor.neus.data import load_cameras
from hhor.neus.mesh import mesh_from_checkpoint
from hhor.neus.deformation import ObjectMotion
from hhor.neus.poses import se3_exp, skew
from hhor.neus.stage import scene_trainer
from hhor.neus.trainer import Trainer
from hhor.post.fill import fill_holes
from hhor.labels import OBJECT
from hhor.post.split import split_object, submesh

REPO = Path(__file__).resolve().parents[1]


def neus_bench_parser(doc: str, variants: list[str], work: str) -> argparse.ArgumentParser:
    """Arguments shared by the NeuS benches: objects, variants, budget profile + overrides, data and work dirs."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", nargs="+", default=["orange"])
    ap.add_argument("--variants", nargs="+", default=variants)
    ap.add_argument("--profile", default="default")
    ap.add_argument("--root", default="data/realism/own")
    ap.add_argument("--work", default=work)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="neus config overrides")
    return ap


def neus_config(profile: str, overrides: list[str]) -> NeusConfig:
    values = dict(yaml.safe_load((REPO / "config/config.yaml").read_text())["neus"])
    if profile != "default":
        values.update((yaml.safe_load((REPO / f"config/profiles/{profile}.yaml").read_text()) or {}).get("neus", {}))
    for kv in overrides:
        key, value = kv.split("=", 1)
        values[key] = yaml.safe_load(value)
    return section(NeusConfig, values, "neus")


def object_part(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Faces of ``mesh`` whose vertices all carry the object label (all components: the bench scores the labels
    and the geometry, not ``split_mesh``'s component filter)."""
    return submesh(mesh, (np.asarray(mesh.vertex_attributes["label"])[mesh.faces] == OBJECT).all(1))


def post_config() -> PostConfig:
    return section(PostConfig, yaml.safe_load((REPO / "config/config.yaml").read_text())["post"], "post")


def se3_log(T: np.ndarray) -> np.ndarray:
    """Twists ξ = (ω, v) (N, 6) of rigid transforms T (N, 4, 4) with ``se3_exp(ξ) = T`` (ω = the rotation vector,
    v = V(ω)⁻¹ t with V = I + b[ω]× + c[ω]×², the factors of :func:`hhor.neus.poses.se3_exp`)."""
    w = Rotation.from_matrix(T[:, :3, :3]).as_rotvec()
    theta = np.linalg.norm(w, axis=1)[:, None, None]
    W = skew(torch.from_numpy(w)).numpy()  # [ω]×
    small = theta < 1e-4
    b = np.where(small, 0.5 - theta**2 / 24, (1 - np.cos(theta)) / np.where(small, 1.0, theta**2))
    c = np.where(small, 1.0 / 6 - theta**2 / 120, (theta - np.sin(theta)) / np.where(small, 1.0, theta**3))
    V = np.eye(3) + b * W + c * W @ W
    return np.concatenate([w, np.linalg.solve(V, T[:, :3, 3:])[..., 0]], 1)


def capture_slip(capture: Path, frames: Path) -> np.ndarray:
    """A synthetic capture's slip at the extracted frames ``frames``: (N, 4, 4) ``S_t = object_to_hand_t · grasp⁻¹``,
    hand frame, metres; the object at frame t sits at ``S_t`` times its grasp pose (where ``gt_mesh.ply`` is)."""
    gt = np.load(capture / "gt" / "capture.npz")
    video_frames = json.loads((frames / "frames.json").read_text())["source_indices"]
    return gt["object_to_hand"][video_frames] @ np.linalg.inv(gt["grasp_object_to_hand"])


def true_slip_twists(capture: Path, frames: Path, scale_mat: np.ndarray) -> np.ndarray:
    """(N, 6) twists of :class:`hhor.neus.deformation.ObjectMotion` that undo the capture's slip
    (:func:`capture_slip`): ``exp(ξ_t) = N⁻¹ S_t⁻¹ N`` in the sphere-normalised frame (``N = scale_mat``)."""
    M = np.linalg.inv(scale_mat) @ np.linalg.inv(capture_slip(capture, frames)) @ scale_mat
    xi = se3_log(M)
    error = np.abs(se3_exp(torch.from_numpy(xi)).numpy() - M).max()
    if error > 1e-6:
        raise ArithmeticError(f"se3_log does not invert se3_exp on the slip of {capture}: error {error:.2e}")
    return xi


def set_true_slip(trainer: Trainer, capture: Path, frames: Path) -> None:
    """Start ``trainer``'s object twists at the capture's true slip (:func:`true_slip_twists`)."""
    motion = trainer.model.deformation
    if not isinstance(motion, ObjectMotion):
        raise ValueError(f"--true-slip needs a deformation variant with deformation_model=object_rigid, got "
                         f"variant {trainer.variant_name!r} with {type(motion).__name__ if motion is not None else 'no deformation'}")
    xi = true_slip_twists(capture, frames, np.asarray(trainer.scene.scale_mat, np.float64))
    with torch.no_grad():
        motion.latents.weight.copy_(torch.from_numpy(xi).to(motion.latents.weight))


def camera_error_medians(trainer: Trainer, capture: Path, frames: Path, cameras: Path, gt_mesh: trimesh.Trimesh) -> dict:
    """Median rotation (°) and centre (mm) errors over the trained frames of the input ``cameras`` and of the trainer's
    refined ones, each against the capture's GT cameras after the similarity alignment (:func:`camera_errors`), and
    their median surface misfit (px; :func:`surface_misfit` on 300 samples of ``gt_mesh``): how far the cameras
    disagree with each other about the object."""
    idx = json.loads((frames / "frames.json").read_text())["source_indices"]
    gt = at_frames(load_ground_truth(capture), idx, str(capture))["w2c"]
    K, w2c_in, _ = load_cameras(cameras / "cameras.npz", len(idx), frames)
    points = sample_points(gt_mesh, 300)
    ids, row = trainer.scene.train_ids, {}
    for name, w2c in (("input", w2c_in), ("refined", trainer.refined_w2c())):
        rot, mm, _ = camera_errors(w2c[ids], gt[ids])
        row[f"{name}_rot_deg"], row[f"{name}_centre_mm"] = float(np.median(rot)), float(np.median(mm))
        row[f"{name}_misfit_px"] = float(np.median(surface_misfit(w2c[ids], gt[ids], K, points)))
    return row


def run(capture: Path, work: Path, variant: str, cfg: NeusConfig, threads: int, tracked: Path | None = None,
        masks: Path | None = None, true_slip: bool = False) -> dict:
    """Train, mesh and score one variant on one capture (module doc) in ``<variant>`` (seed 0) or
    ``<variant>_seed<s>``, so that no seed resumes another's checkpoint. Returns the row that ``quality.json`` holds."""
    if tracked is None:
        frames, cameras = work / "frames", work / "cameras_gt"
        if not (frames / "frames.json").is_file():
            extract_frames(capture, frames)
        if not (cameras / "cameras_sphere.npz").is_file():
            write_bench_cameras(capture, frames, cameras)
    else:
        frames, cameras = tracked / capture.name / "frames", tracked / capture.name / "hand"
        work = work.with_name(f"{work.name}_tracked")
    semantics = capture / "gt" / "semantic.npz"
    if masks is not None:
        semantics = masks / capture.name / "labels"
        work = work.with_name(f"{work.name}_masks")
    if true_slip:
        work = work.with_name(f"{work.name}_true_slip")
    out = work / (variant if cfg.seed == 0 else f"{variant}_seed{cfg.seed}")
    w0, c0 = time.perf_counter(), time.process_time()
    trainer = scene_trainer(frames, cameras, semantics, out, variant, cfg, threads)
    if true_slip:
        set_true_slip(trainer, capture, frames)  # a resumed run then loads its own twists over these
    metrics = trainer.write_outputs(trainer.train())
    mesh = mesh_from_checkpoint(out / "checkpoint.pt", out / "mesh.ply", cfg, frames, semantics)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    gt = trimesh.load(capture / "gt_mesh.ply", process=False)
    camera_scores = camera_error_medians(trainer, capture, frames, cameras, gt)
    part = object_part(mesh)
    cd = mesh_chamfer(part, gt, 50_000) if len(part.faces) else float("nan")
    icp_pct = score_meshes(part, gt, EvalConfig(), canonical=False)[0]["cd_pct"] if len(part.faces) else float("nan")
    scores = {"cd_canonical_pct": float("nan"), "cd_pct": float("nan")}
    if len(part.faces):  # else split_mesh has nothing to keep: NaN like the columns above
        post = post_config()
        filled = fill_holes(split_object(mesh, post), post)
        filled.export(out / "object_filled.ply")
        scores = score_meshes(filled, gt, EvalConfig(), canonical=True)[0]
    row = {"object": capture.name, "variant": variant, "seed": cfg.seed, "minutes": wall / 60, "cpu_minutes": cpu / 60, "chamfer_mm": cd * 1e3,
           "pct_diag": 100 * cd / bbox_diagonal(gt), "icp_pct_diag": icp_pct,
           "filled_pct_diag": scores["cd_canonical_pct"], "filled_icp_pct_diag": scores["cd_pct"], "train_frames": metrics["train_frames"],
           "holdout_psnr": metrics["holdout_psnr_fg"],
           "holdout_psnr_object": metrics["holdout_psnr_object"], "iterations": metrics["iterations"], **camera_scores}
    (out / "quality.json").write_text(json.dumps(row, indent=1))
    return row


def main() -> None:
    parser = neus_bench_parser(__doc__, ["ours"], "results/bench_neus_quality")
    parser.add_argument("--tracked", type=Path, default=None, help="bench_hand_fit work dir whose tracked cameras to train on")
    parser.add_argument("--masks", type=Path, default=None, help="make_masks outputs <DIR>/<obj>/labels to train on instead of the GT maps")
    parser.add_argument("--true-slip", action="store_true", help="start the object twists (object_rigid) at the capture's true slip")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="train each object and variant once per neus.seed")
    args = parser.parse_args()
    if args.true_slip and args.tracked is not None:
        parser.error("--true-slip needs the GT cameras: the capture's slip is given in the GT hand frame, not the tracked one")
    if args.seeds is not None and any(kv.split("=", 1)[0] == "seed" for kv in args.set):
        parser.error("--seeds and --set seed=... both set neus.seed: give one of them")
    if args.seeds is not None and len(set(args.seeds)) != len(args.seeds):
        parser.error(f"--seeds lists a seed twice: {' '.join(map(str, args.seeds))}")
    cfg = neus_config(args.profile, args.set)
    seeds = [cfg.seed] if args.seeds is None else args.seeds
    rows = [run(Path(args.root) / obj, Path(args.work) / args.profile / obj, variant, replace(cfg, seed=seed), args.threads,
                args.tracked, args.masks, args.true_slip)
            for seed in seeds for obj in args.objects for variant in args.variants]
    print(f"profile {args.profile}  cameras {args.tracked or 'groundtruth'}  maps {args.masks or 'groundtruth'}  overrides {' '.join(args.set) or '-'}"
          + ("  object twists from the true slip" if args.true_slip else ""))
    print(f"{'object':14s} {'variant':12s} {'min':>6s} {'cpu min':>8s} {'CD mm':>7s} {'% diag':>7s} {'ICP %':>7s} {'fill %':>7s} {'fill ICP':>8s} {'PSNR':>6s} {'PSNR ob':>7s} {'cam ° in/out':>13s} {'cam mm in/out':>14s} {'cam px in/out':>13s}")
    for r in rows:
        psnr = float("nan") if r["holdout_psnr"] is None else r["holdout_psnr"]
        psnr_obj = float("nan") if r["holdout_psnr_object"] is None else r["holdout_psnr_object"]
        print(f"{r['object']:14s} {r['variant']:12s} {r['minutes']:6.1f} {r['cpu_minutes']:8.1f} {r['chamfer_mm']:7.2f} "
              f"{r['pct_diag']:7.2f} {r['icp_pct_diag']:7.2f} {r['filled_pct_diag']:7.2f} {r['filled_icp_pct_diag']:8.2f} {psnr:6.2f} {psnr_obj:7.2f}"
              f" {r['input_rot_deg']:6.2f}/{r['refined_rot_deg']:<6.2f} {r['input_centre_mm']:6.1f}/{r['refined_centre_mm']:<7.1f}"
              f" {r['input_misfit_px']:6.1f}/{r['refined_misfit_px']:<6.1f}"
              + (f"  seed {r['seed']}" if args.seeds is not None else ""))
    if args.seeds is not None:
        print_seed_spread(rows, args.variants, seeds)


def seed_spread(rows: list[dict], key: str) -> tuple[np.ndarray, float, float]:
    """Means over the objects of ``row[key]`` per seed (S,) (rows in seed order, the same objects for each seed),
    their mean and their sample standard deviation over the seeds (NaN for one seed)."""
    by_seed: dict[int, list[float]] = {}
    for r in rows:
        by_seed.setdefault(r["seed"], []).append(r[key])
    means = np.array([np.mean(v) for v in by_seed.values()])
    return means, float(means.mean()), float(means.std(ddof=1)) if len(means) > 1 else float("nan")


def print_seed_spread(rows: list[dict], variants: list[str], seeds: list[int]) -> None:
    print(f"mean over the objects per seed ({' '.join(map(str, seeds))}); mean and standard deviation over the seeds")
    for variant in variants:
        mine = [r for r in rows if r["variant"] == variant]
        for key, name in (("pct_diag", "% diag"), ("filled_pct_diag", "fill %")):
            means, mean, sd = seed_spread(mine, key)
            print(f"{variant:12s} {name:7s} {' '.join(f'{m:6.3f}' for m in means)}   mean {mean:6.3f}  sd {sd:6.3f}")


if __name__ == "__main__":
    main()
