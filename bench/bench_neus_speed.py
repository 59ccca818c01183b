"""Training iterations/s of the NeuS field backends side by side, at equal rays × samples, on one scene.

    python bench/bench_neus_speed.py [--rays 256 512] [--samples 32 32] [--iterations 10] [--threads 2] [--no-skip]

Scene: :func:`hhor.neus.data.toy_scene` (a ball seen from a ring of cameras), variant ``vanilla``. Each backend is
run with the configured sample skipping / eikonal subset (``neus.skip_weight``, ``neus.eikonal_fraction``) and,
unless ``--no-skip``, also without them (every sample rendered with gradients, as in plain NeuS). Backends run
interleaved in one process (rounds of ``--iterations`` steps each, best round reported) because the CPU is shared.
Prints wall-clock it/s, process CPU seconds per iteration, and the ratio to ``mlp`` with the same settings, for each
batch size in ``--rays`` (default 256 and the default profile's 512). On CPU the ``grid`` backend runs the fused
kernels of :mod:`hhor.neus.trilinear` and :class:`~hhor.neus.optim.RowSparseAdam`; ``--torch-ops`` measures it with
the plain PyTorch formulation instead (what the CUDA path runs). ``--device cuda`` runs both backends on the GPU.
"""

import argparse
import tempfile
import time
from dataclasses import replace

import torch

from hhor.config import NeusConfig
from hhor.neus.data import toy_scene
from hhor.neus.encodings import MultiResGrid
from hhor.neus.optim import RowSparseAdam
from hhor.neus.trainer import Trainer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rays", type=int, nargs="+", default=[256, 512])
    ap.add_argument("--samples", type=int, nargs=2, default=(32, 32))
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--backends", nargs="+", default=["grid", "mlp"])
    ap.add_argument("--no-skip", action="store_true", help="only the configured settings, not also the all-samples run")
    ap.add_argument("--torch-ops", action="store_true", help="grid and optimiser without the fused CPU kernels")
    ap.add_argument("--device", choices=["cpu", "cuda"], default="cpu", help="where the trainings run (cuda: torch ops)")
    args = ap.parse_args()
    if args.torch_ops:
        MultiResGrid.fused_cpu = RowSparseAdam.fused_cpu = False
    torch.set_num_threads(args.threads)
    base = NeusConfig()
    settings = [("skip", {})] + ([] if args.no_skip else [("all", {"skip_weight": 0.0, "eikonal_fraction": 1.0})])
    trainers = {}
    tmp = tempfile.TemporaryDirectory()
    for rays, (setting, over) in ((r, so) for r in args.rays for so in settings):
        for backend in args.backends:
            cfg = replace(base, backend=backend, batch_rays=rays, n_samples=args.samples[0], n_importance=args.samples[1],
                          up_sample_steps=2 if args.samples[1] else 0, iterations=10**6, device=args.device, **over)
            trainer = Trainer(toy_scene(size=64), cfg, "vanilla", f"{tmp.name}/{rays}_{setting}_{backend}")
            for _ in range(20 if backend == "grid" else 3):  # warm-up: past the first steps where the sphere fills the view
                trainer.step()
            trainers[(rays, setting, backend)] = trainer
    best = {k: (float("inf"), float("inf"), 0.0) for k in trainers}
    for _ in range(args.rounds):
        for key, trainer in trainers.items():
            w0, c0, kept = time.perf_counter(), time.process_time(), 0.0
            for _ in range(args.iterations):
                kept += trainer.step()["kept"]
            if args.device == "cuda":
                torch.cuda.synchronize()
            wall, cpu = (time.perf_counter() - w0) / args.iterations, (time.process_time() - c0) / args.iterations
            if wall < best[key][0]:
                best[key] = (wall, cpu, kept / args.iterations)
    print(f"device {args.device}  samples {sum(args.samples)}  threads {args.threads}  skip_weight {base.skip_weight}  eikonal_fraction "
          f"{base.eikonal_fraction}  grid kernels {'torch ops' if args.torch_ops or args.device == 'cuda' else 'fused (CPU)'}  "
          f"(best of {args.rounds} rounds x {args.iterations} its)")
    print(f"{'rays':>5s} {'setting':8s} {'backend':8s} {'it/s':>8s} {'cpu s/it':>9s} {'kept':>6s} {'x mlp':>7s}")
    for (rays, setting, backend), (wall, cpu, kept) in best.items():
        ref = best.get((rays, setting, "mlp"), (wall,))[0]
        print(f"{rays:5d} {setting:8s} {backend:8s} {1 / wall:8.3f} {cpu:9.3f} {kept:6.2f} {ref / wall:7.1f}")


if __name__ == "__main__":
    main()
