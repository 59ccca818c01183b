"""Benchmark of hhor.capture.render: 30 frames of a hand-held-object-like scene at 640x480.

A 2.5k-vertex icosphere stands in for the hand, a 50k-face sphere for the object and a cylinder for the forearm,
over the procedural background, lit by a soft light. Prints ms per frame by stage and Embree rays per second.

    python bench/bench_render.py [--frames 30] [--width 640] [--height 480] [--save /tmp/render_example.png]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import trimesh
from PIL import Image

from hhor.camera import default_intrinsics, rigid
from hhor.capture.background import fbm, make_background
from hhor.capture.render import Light, Part, Renderer, apply_sensor


ALBEDO_SECONDS = [0.0]  # time spent in the textures below (part of 'shading')


def timed(fn):
    def wrapped(p, f, b):
        start = time.perf_counter()
        out = fn(p, f, b)
        ALBEDO_SECONDS[0] += time.perf_counter() - start
        return out

    return wrapped


@timed
def skin(p, f, b):
    return np.clip(np.array([0.82, 0.62, 0.52]) * (0.9 + 0.2 * fbm(p * 60, 1, 3))[:, None], 0, 1)


@timed
def checker(p, f, b):
    odd = (np.floor(p[:, 0] * 40) + np.floor(p[:, 1] * 40) + np.floor(p[:, 2] * 40)) % 2
    return np.where(odd[:, None] == 0, [0.85, 0.2, 0.15], [0.9, 0.85, 0.3])


def scene_poses(k: int, frames: int) -> list[np.ndarray]:
    """Poses (hand, object, forearm) at frame k: the object turns about its vertical axis, the group drifts."""
    a = 2 * np.pi * k / frames
    centre = np.array([0.03 * np.cos(a), 0.02 * np.sin(a), 0.45])
    spin = trimesh.transformations.rotation_matrix(a, [0, 1, 0])[:3, :3]
    arm = (trimesh.transformations.rotation_matrix(-0.9, [0, 0, 1])[:3, :3]
           @ trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])[:3, :3])
    return [rigid(np.eye(3), centre + [0.05, 0.06, -0.03]), rigid(spin, centre),
            rigid(arm, centre + [0.2, 0.2, 0.05])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--save", default="/tmp/render_example.png", help="where to write frame 0 after the sensor")
    args = ap.parse_args()
    w, h = args.width, args.height
    K = default_intrinsics(w, h)
    light = Light(position=np.array([-0.2, -0.5, 0.1]), intensity=1.0, ambient=0.3, radius=0.03)
    start = time.perf_counter()
    bg = make_background(K, w, h, light, seed=0)
    bg_s = time.perf_counter() - start
    hand = trimesh.creation.icosphere(subdivisions=4, radius=0.045)
    obj = trimesh.creation.uv_sphere(radius=0.06, count=[112, 112])
    arm = trimesh.creation.cylinder(radius=0.035, height=0.4, sections=48)
    parts = [Part(hand, skin, 1, specular=0.15, roughness=0.6), Part(obj, checker, 2, specular=0.4, roughness=0.35),
             Part(arm, skin, 3, specular=0.1, roughness=0.6)]
    start = time.perf_counter()
    renderer = Renderer(parts, K, w, h, light, background=bg)
    build_s = time.perf_counter() - start
    print(f"scene: hand {len(hand.vertices)} verts, object {len(obj.faces)} faces, forearm {len(arm.faces)} faces, "
          f"{w}x{h}; background {bg_s:.2f} s (once), BVH build {build_s * 1e3:.0f} ms (once)")
    seconds, rays = {}, {}
    rng = np.random.default_rng(0)
    ALBEDO_SECONDS[0] = 0.0
    cpu0 = time.process_time()
    for k in range(args.frames):
        res = renderer.render(scene_poses(k, args.frames))
        for key, v in renderer.last_timings.items():
            seconds[key] = seconds.get(key, 0.0) + v
        for key, v in renderer.last_ray_counts.items():
            rays[key] = rays.get(key, 0) + v
        if k == 0:
            Image.fromarray(apply_sensor(res.rgb, rng)).save(args.save)
    cpu = (time.process_time() - cpu0) / args.frames * 1e3
    start = time.perf_counter()
    for _ in range(5):
        apply_sensor(res.rgb, rng)
    sensor_ms = (time.perf_counter() - start) / 5 * 1e3
    n = args.frames
    print(f"\n{'stage':<12}{'ms/frame':>10}{'rays/frame':>12}{'Mrays/s':>9}")
    for key in ("primary", "shading", "shadows", "antialias", "total"):
        ms = seconds.get(key, 0.0) / n * 1e3
        r = rays.get("shadow" if key == "shadows" else key)
        extra = f"{r / n:>12.0f}{r / seconds[key] / 1e6:>9.2f}" if r else ""
        print(f"{key:<12}{ms:>10.1f}{extra}")
        if key == "shading":
            print(f"{'  textures':<12}{ALBEDO_SECONDS[0] / n * 1e3:>10.1f}  (the scene's albedo functions)")
    total_rays = sum(rays.values())
    print(f"{'all rays':<12}{'':>10}{total_rays / n:>12.0f}{total_rays / seconds['total'] / 1e6:>9.2f}")
    print(f"{'sensor':<12}{sensor_ms:>10.1f}")
    print(f"{'CPU time':<12}{cpu:>10.1f}  (process CPU ms per render; compare with total on a busy machine)")
    print(f"\n300-frame video: ~{(seconds['total'] / n * 1e3 + sensor_ms) * 300 / 1e3:.0f} s; frame 0 -> {args.save}")


if __name__ == "__main__":
    main()
