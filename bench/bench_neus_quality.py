"""Object Chamfer and held-out PSNR of NeuS trained with GT cameras and GT semantic maps, per object and variant.

    python bench/bench_neus_quality.py [--objects orange bottle] [--variants ours] [--profile default]
        [--root data/realism/own] [--work results/bench_neus_quality] [--set key=value ...]
        [--tracked results/bench_hand/own]

For each object of ``--root`` (a synthetic capture with ``gt/`` and ``gt_mesh.ply``): extract frames, write the
GT cameras, train the variant with the ``neus`` budget of ``--profile`` (config/config.yaml + the profile, then
``--set`` overrides), extract the mesh, keep the faces whose three vertices are labelled object (2), and compare with
``gt_mesh.ply`` (the object at its grasp pose, hand-canonical frame, metres) by :func:`hhor.eval.geometry.mesh_chamfer`
— symmetric, unsquared, both directions averaged, area-uniform surface samples, no ICP, no scaling — and by the
``evaluate`` rule's metric (:func:`hhor.eval.evaluate.score_meshes`: GT-bbox normalisation, multi-start rigid ICP).
The pipeline's object mesh — ``split_mesh`` then ``fill_mesh`` with config.yaml's ``post`` section — is scored too,
canonical (no ICP) and after ICP, as the ``evaluate`` rule scores ``object_filled.ply``: the Poisson fill closes
the surface the hand covered, which the bare object part lacks.
``--tracked DIR`` trains on the tracked cameras ``DIR/<obj>/hand/cameras.npz`` and the frames ``DIR/<obj>/frames``
of ``bench/bench_hand_fit.py`` instead of the GT cameras: their world frame is the fitted hand's, so only the ICP
columns are meaningful. ``--masks DIR`` trains on the semantic maps ``DIR/<obj>/labels`` (``make_masks`` outputs)
instead of the GT maps; the object PSNR is then taken over their object pixels.
Prints: object, variant, minutes (training + meshing, wall), CPU minutes, Chamfer (mm), % of the GT bbox diagonal,
the same after ICP, the filled object's % canonical and after ICP, held-out PSNR on the object+hand mask and on the object mask. The ``camera`` vs ``deformation`` rows on a capture
with slip (the default captures have 2 mm / 2°) are the deformation-field experiment. Work directories are reused (training resumes from its checkpoint).
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import trimesh
import yaml

from hhor.config import EvalConfig, NeusConfig, PostConfig, section
from hhor.eval.evaluate import score_meshes
from hhor.eval.geometry import bbox_diagonal, mesh_chamfer
from hhor.frames import extract_frames
from hhor.neus.data import write_groundtruth_cameras
from hhor.neus.mesh import mesh_from_checkpoint
from hhor.neus.trainer import train_variant
from hhor.post.fill import fill_holes
from hhor.post.split import OBJECT, split_object, submesh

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


def run(capture: Path, work: Path, variant: str, cfg: NeusConfig, threads: int, tracked: Path | None = None,
        masks: Path | None = None) -> dict:
    if tracked is None:
        frames, cameras = work / "frames", work / "cameras_gt"
        if not (frames / "frames.json").is_file():
            extract_frames(capture, frames)
        if not (cameras / "cameras_sphere.npz").is_file():
            write_groundtruth_cameras(capture, frames, cameras)
    else:
        frames, cameras = tracked / capture.name / "frames", tracked / capture.name / "hand"
        work = work.with_name(f"{work.name}_tracked")
    semantics = capture / "gt" / "semantic.npz"
    if masks is not None:
        semantics = masks / capture.name / "labels"
        work = work.with_name(f"{work.name}_masks")
    out = work / variant
    w0, c0 = time.perf_counter(), time.process_time()
    metrics = train_variant(frames, cameras, semantics, out, variant, cfg, threads=threads)
    mesh = mesh_from_checkpoint(out / "checkpoint.pt", out / "mesh.ply", cfg, frames, semantics)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    gt = trimesh.load(capture / "gt_mesh.ply", process=False)
    part = object_part(mesh)
    cd = mesh_chamfer(part, gt, 50_000) if len(part.faces) else float("nan")
    icp_pct = score_meshes(part, gt, EvalConfig(), canonical=False)[0]["cd_pct"] if len(part.faces) else float("nan")
    scores = {"cd_canonical_pct": float("nan"), "cd_pct": float("nan")}
    if len(part.faces):  # else split_mesh has nothing to keep: NaN like the columns above
        post = post_config()
        filled = fill_holes(split_object(mesh, post), post)
        filled.export(out / "object_filled.ply")
        scores = score_meshes(filled, gt, EvalConfig(), canonical=True)[0]
    row = {"object": capture.name, "variant": variant, "minutes": wall / 60, "cpu_minutes": cpu / 60, "chamfer_mm": cd * 1e3,
           "pct_diag": 100 * cd / bbox_diagonal(gt), "icp_pct_diag": icp_pct,
           "filled_pct_diag": scores["cd_canonical_pct"], "filled_icp_pct_diag": scores["cd_pct"], "train_frames": metrics["train_frames"],
           "holdout_psnr": metrics["holdout_psnr_fg"],
           "holdout_psnr_object": metrics["holdout_psnr_object"], "iterations": metrics["iterations"]}
    (out / "quality.json").write_text(json.dumps(row, indent=1))
    return row


def main() -> None:
    parser = neus_bench_parser(__doc__, ["ours"], "results/bench_neus_quality")
    parser.add_argument("--tracked", type=Path, default=None, help="bench_hand_fit work dir whose tracked cameras to train on")
    parser.add_argument("--masks", type=Path, default=None, help="make_masks outputs <DIR>/<obj>/labels to train on instead of the GT maps")
    args = parser.parse_args()
    cfg = neus_config(args.profile, args.set)
    rows = [run(Path(args.root) / obj, Path(args.work) / args.profile / obj, variant, cfg, args.threads, args.tracked, args.masks)
            for obj in args.objects for variant in args.variants]
    print(f"profile {args.profile}  cameras {args.tracked or 'groundtruth'}  maps {args.masks or 'groundtruth'}  overrides {' '.join(args.set) or '-'}")
    print(f"{'object':14s} {'variant':12s} {'min':>6s} {'cpu min':>8s} {'CD mm':>7s} {'% diag':>7s} {'ICP %':>7s} {'fill %':>7s} {'fill ICP':>8s} {'PSNR':>6s} {'PSNR ob':>7s}")
    for r in rows:
        psnr = float("nan") if r["holdout_psnr"] is None else r["holdout_psnr"]
        psnr_obj = float("nan") if r["holdout_psnr_object"] is None else r["holdout_psnr_object"]
        print(f"{r['object']:14s} {r['variant']:12s} {r['minutes']:6.1f} {r['cpu_minutes']:8.1f} {r['chamfer_mm']:7.2f} "
              f"{r['pct_diag']:7.2f} {r['icp_pct_diag']:7.2f} {r['filled_pct_diag']:7.2f} {r['filled_icp_pct_diag']:8.2f} {psnr:6.2f} {psnr_obj:7.2f}")


if __name__ == "__main__":
    main()
