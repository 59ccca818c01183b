"""Does the deformation field learn the hand–object slip? Its per-frame warp against the capture's true slip.

    python bench/bench_deformation_slip.py [--results results] [--captures data/synthetic] [--objects orange ...]
        [--variants deformation ours] [--set deformation_model=object_rigid]

For each trained variant with a deformation field (``results/<id>/neus/<variant>/checkpoint.pt``) and its
synthetic capture (``<captures>/<id>``: ``gt_mesh.ply`` in the hand-canonical frame, ``gt/capture.npz`` with the
per-video-frame ``object_to_hand`` and the rest grasp), on 4000 points of the GT surface ``x`` (metres):

- learned: ``|W(x, e_t) − W(x, ē)|`` per frame t, the warp of the frame's code against that of the mean code (the
  warp has a gauge freedom, so only its differences between frames mean anything; ``extract_mesh`` uses ``ē``);
- true: ``|S_t x − mean_t S_t x|`` with ``S_t = object_to_hand_t · grasp⁻¹``, the slip about its mean.

Prints per object and variant the medians over frames of the per-frame median distance (mm), their ranges, and the
correlation of the two over frames (a field that learned the slip gives similar sizes and a correlation near 1).
"""

import argparse
from pathlib import Path

import numpy as np
import torch
import trimesh

from bench_neus_quality import capture_slip, neus_config
from hhor.neus.stage import build_trainer

ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("--results", type=Path, default=Path("results"))
ap.add_argument("--captures", type=Path, default=Path("data/synthetic"))
ap.add_argument("--objects", nargs="+", default=["orange", "bottle", "cat", "david"])
ap.add_argument("--variants", nargs="+", default=["deformation", "ours"])
ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                help="neus config overrides (checkpoints record their deformation model; older ones need it here)")
args = ap.parse_args()

print(f"{'object':12s} {'variant':12s} {'learned mm':>10s} {'range':>12s} {'true mm':>8s} {'range':>12s} {'corr':>6s} {'left mm':>8s}")
for obj in args.objects:
    x = trimesh.sample.sample_surface(trimesh.load(args.captures / obj / "gt_mesh.ply"), 4000, seed=0)[0]
    slip = capture_slip(args.captures / obj, args.results / obj / "frames")  # (N, 4, 4)
    moved = np.einsum("nij,pj->npi", slip[:, :3, :3], x) + slip[:, None, :3, 3]  # (N, P, 3)
    true = 1000 * np.median(np.linalg.norm(moved - moved.mean(0), axis=2), axis=1)  # (N,)
    for variant in args.variants:
        checkpoint = args.results / obj / "neus" / variant / "checkpoint.pt"
        if not checkpoint.is_file():
            print(f"{obj:12s} {variant:12s} no checkpoint at {checkpoint}")
            continue
        trainer = build_trainer(checkpoint, neus_config("default", args.set))
        renderer, scale_mat = trainer.model, np.asarray(trainer.scene.scale_mat, dtype=np.float64)
        if renderer.deformation is None:
            print(f"{obj:12s} {variant:12s} has no deformation field")
            continue
        scale = float(scale_mat[0, 0])
        xn = torch.tensor((x - scale_mat[:3, 3]) / scale, dtype=torch.float32)  # sphere-normalised, as rendered
        frame = lambda t: torch.full((len(xn),), t)
        seen = torch.tensor((moved - scale_mat[:3, 3]) / scale, dtype=torch.float32)  # (N, P, 3) normalised
        with torch.no_grad():
            mean_warp = renderer.warp(xn, None)
            learned = np.array([1000 * scale * (renderer.warp(xn, frame(t)) - mean_warp).norm(dim=1).median().item()
                                for t in range(len(slip))])
            canonical = torch.stack([renderer.warp(seen[t], frame(t)) for t in range(len(slip))])
        left = 1000 * scale * (canonical - canonical.mean(0)).norm(dim=2).median(1).values.numpy()
        corr = np.corrcoef(learned, true)[0, 1]
        print(f"{obj:12s} {variant:12s} {np.median(learned):10.2f} {learned.min():5.2f}-{learned.max():6.2f} "
              f"{np.median(true):8.2f} {true.min():5.2f}-{true.max():6.2f} {corr:6.2f} {np.median(left):8.2f}")
