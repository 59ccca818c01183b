"""Benchmarks only: a synthetic capture's true cameras with a bounding sphere of the true hand keypoints and object
mesh (margin 1.15), for the NeuS benches that study the reconstruction without any hand fit. The workflow's oracle
(results/oracle/) builds its sphere from the hand fit instead, as the method does (hhor.neus.data)."""

import json
from pathlib import Path

import numpy as np
import trimesh

from hhor.capture.groundtruth import at_frames, load_ground_truth
from hhor.neus.data import write_cameras


def write_bench_cameras(capture_dir: str | Path, frames_dir: str | Path, out_dir: str | Path, margin: float = 1.15) -> None:
    """``cameras.npz`` + ``cameras_sphere.npz`` of the capture's true cameras at the extracted frames of ``frames_dir``."""
    capture_dir = Path(capture_dir)
    gt = load_ground_truth(capture_dir)
    idx = json.loads((Path(frames_dir) / "frames.json").read_text())["source_indices"]
    c2w = np.linalg.inv(gt["w2c"])
    keypoints = np.einsum("tij,tkj->tki", c2w[:, :3, :3], gt["keypoints_3d"]) + c2w[:, None, :3, 3]
    mesh = trimesh.load(capture_dir / "gt_mesh.ply", process=False)
    points = np.concatenate([keypoints.reshape(-1, 3), np.asarray(mesh.vertices)])
    write_cameras(out_dir, gt["K"], at_frames(gt, idx, str(capture_dir))["w2c"], points, margin)
