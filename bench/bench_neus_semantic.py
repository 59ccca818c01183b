"""Object-part diagnosis at reduced cost: train one variant on half-resolution frames (GT cameras, GT semantic maps),
then score the object part of the mesh under several vertex-labelling modes, plus an oracle labelling.

    python bench/bench_neus_semantic.py --object orange --variant ours --iterations 300 [--scale 0.5]
        [--set key=value ...] [--tag name]

Rows: label mode (semantic head at the vertex, just inside it, or ``views``: votes of the training semantic maps),
object-face fraction, Chamfer (mm) of the object part vs ``gt_mesh.ply`` (no ICP), % of the GT bbox
diagonal, label accuracy (vertices within ``--tol`` mm of the GT object count as object, the others as hand).
``oracle`` labels vertices by that distance rule: the Chamfer floor set by the geometry alone.
"""

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from bench_neus_quality import neus_config  # noqa: E402  (run from bench/ or with bench on sys.path)
from groundtruth_cameras import write_bench_cameras  # bench/ on sys.path, as for bench_neus_quality
from hhor.eval.geometry import bbox_diagonal, mesh_chamfer
from hhor.frames import extract_frames
from hhor.neus.data import Scene, load_scene
from hhor.neus.mesh import extract_mesh
from hhor.neus.trainer import Trainer
from hhor.labels import OBJECT
from hhor.post.split import submesh


def downscale(scene: Scene, s: float) -> Scene:
    if s == 1.0:
        return scene
    H, W = scene.hw
    w, h = round(W * s), round(H * s)
    imgs = np.stack([cv2.resize(i, (w, h), interpolation=cv2.INTER_AREA) for i in scene.images.numpy()])
    labs = np.stack([cv2.resize(l, (w, h), interpolation=cv2.INTER_NEAREST) for l in scene.labels.numpy()])
    K = scene.K.clone()
    K[0] *= w / W
    K[1] *= h / H
    return Scene(torch.from_numpy(imgs), torch.from_numpy(labs), K, scene.c2w, scene.scale_mat, scene.train_ids, scene.holdout_ids)


def score(mesh: trimesh.Trimesh, labels: np.ndarray, gt: trimesh.Trimesh, gt_obj_vertex: np.ndarray) -> dict:
    faces = (labels[mesh.faces] == OBJECT).all(1)
    cd = mesh_chamfer(submesh(mesh, faces), gt, 30_000) if faces.any() else float("nan")
    return {"object_faces": faces.mean(), "chamfer_mm": cd * 1e3, "pct_diag": 100 * cd / bbox_diagonal(gt),
            "label_acc": float(((labels == 2) == gt_obj_vertex).mean())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--object", default="orange")
    ap.add_argument("--variant", default="ours")
    ap.add_argument("--iterations", type=int, default=300)
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--root", default="data/realism/own")
    ap.add_argument("--work", default="results/bench_neus_semantic")
    ap.add_argument("--tag", default="base")
    ap.add_argument("--tol", type=float, default=3.0, help="mm: vertices this close to the GT object are 'object'")
    ap.add_argument("--offsets", type=float, nargs="*", default=[0.01, 0.02, 0.04], help="'inside' offsets (normalised)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = neus_config("default", [f"iterations={args.iterations}", "mesh_resolution=128", *args.set])
    capture = Path(args.root) / args.object
    base = Path("results/bench_neus_quality/default") / args.object
    frames, cameras = base / "frames", base / "cameras_gt"
    if not (frames / "frames.json").is_file():
        extract_frames(capture, frames)
    if not (cameras / "cameras_sphere.npz").is_file():
        write_bench_cameras(capture, frames, cameras)
    scene = downscale(load_scene(frames, cameras, capture / "gt" / "semantic.npz", cfg.holdout_every), args.scale)
    out = Path(args.work) / args.object / f"{args.variant}_{args.iterations}_{args.tag}"
    trainer = Trainer(scene, cfg, args.variant, out)
    t0 = time.perf_counter()
    stats = trainer.train(progress_bar=False)
    metrics = trainer.write_outputs(stats)
    minutes = (time.perf_counter() - t0) / 60
    hits, total = 0, 0
    for fid in scene.holdout_ids:  # rendered semantics vs GT, on GT hand/object pixels (quarter of the frame size)
        r = trainer.render_image(int(fid), 0.25)
        h, w = r["semantic"].shape
        g = cv2.resize(scene.labels[fid].numpy(), (w, h), interpolation=cv2.INTER_NEAREST)
        fg = g > 0
        hits, total = hits + int((r["semantic"][fg] == g[fg]).sum()), total + int(fg.sum())
    sem_acc = hits / max(total, 1)
    gt = trimesh.load(capture / "gt_mesh.ply", process=False)
    rows = {}
    train = scene.train_ids
    views = (scene.K.numpy(), trainer.refined_w2c()[train], scene.labels[train].numpy())
    for name, mode, offset, v in ([("surface", "surface", 0.0, None)] + [(f"inside{o:g}", "inside", o, None) for o in args.offsets]
                                  + [("views", "surface", 0.0, views)]):
        mesh = extract_mesh(trainer.model, scene.scale_mat, cfg.mesh_resolution, label_mode=mode, label_offset=offset, views=v)
        if not rows:
            gt_obj = cKDTree(gt.sample(100_000)).query(mesh.vertices)[0] < args.tol * 1e-3
            rows["oracle"] = score(mesh, np.where(gt_obj, 2, 1), gt, gt_obj)
            mesh.export(out / "mesh.ply")
        rows[name] = score(mesh, np.asarray(mesh.vertex_attributes["label"]), gt, gt_obj)
    result = {"object": args.object, "variant": args.variant, "iterations": args.iterations, "tag": args.tag, "set": args.set,
              "minutes": minutes, "psnr_fg": metrics["holdout_psnr_fg"], "psnr_object": metrics["holdout_psnr_object"],
              "semantic_loss": stats.get("semantic"), "rendered_label_acc": sem_acc, "rows": rows}
    (out / "semantic.json").write_text(json.dumps(result, indent=1))
    print(f"{args.object} {args.variant} {args.iterations} it [{args.tag}] {minutes:.1f} min  PSNR fg {metrics['holdout_psnr_fg']:.2f} "
          f"obj {metrics['holdout_psnr_object']:.2f}  sem loss {stats.get('semantic', float('nan')):.4f}  rendered label acc {sem_acc:.3f}")
    for k, r in rows.items():
        print(f"  {k:14s} obj faces {r['object_faces']:.3f}  CD {r['chamfer_mm']:6.2f} mm  {r['pct_diag']:5.2f} %  acc {r['label_acc']:.3f}")


if __name__ == "__main__":
    main()
