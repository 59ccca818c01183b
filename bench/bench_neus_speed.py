"""Training iterations/s of the NeuS field backends side by side, at equal rays × samples, on one scene.

    python bench/bench_neus_speed.py [--rays 512] [--samples 32 32] [--iterations 5] [--threads 2]

Uses the synthetic tiny scene of the tests (a ball seen from a ring of cameras), variant ``vanilla``.
"""

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_neus import _tiny_scene  # noqa: E402

from hhor.config import NeusConfig  # noqa: E402
from hhor.neus.trainer import Trainer  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rays", type=int, default=512)
    ap.add_argument("--samples", type=int, nargs=2, default=(32, 32))
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    for backend in ("grid", "mlp"):
        cfg = replace(NeusConfig(), backend=backend, batch_rays=args.rays, n_samples=args.samples[0], n_importance=args.samples[1],
                      up_sample_steps=2 if args.samples[1] else 0, iterations=10**6)
        with tempfile.TemporaryDirectory() as tmp:
            trainer = Trainer(_tiny_scene(size=64), cfg, "vanilla", tmp)
            trainer.step()  # warm-up
            t0 = time.perf_counter()
            for _ in range(args.iterations):
                trainer.step()
            rows.append((backend, args.iterations / (time.perf_counter() - t0)))
    print(f"rays {args.rays} x samples {sum(args.samples)}  device {trainer.device}  threads {args.threads}")
    print(f"{'backend':8s} {'it/s':>8s} {'x mlp':>7s}")
    for backend, its in rows:
        print(f"{backend:8s} {its:8.3f} {its / rows[1][1]:7.1f}")


if __name__ == "__main__":
    main()
