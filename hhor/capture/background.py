"""Procedural room behind the hand: the empty background photo of a synthetic capture.

A plastered or papered back wall with a poster and a shelf of books, a wooden table top in the lower part of the
image and a box and a can on the table far from the centre. The geometry is built as meshes in the camera frame and
shaded once with :class:`hhor.capture.render.Renderer` (same light, soft shadows), so the per-frame renderer only
has to add the shadows the hand and object cast on it. Everything is deterministic for a seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from hhor.camera import pixel_rays
from hhor.capture.noise import fbm, value_noise
from hhor.capture.render import Light, Part, Renderer, linear_to_srgb, luminance

WALL_COLOURS = [(0.86, 0.84, 0.80), (0.78, 0.82, 0.84), (0.85, 0.80, 0.70), (0.74, 0.78, 0.72), (0.90, 0.89, 0.87)]
WOOD_COLOURS = [((0.66, 0.48, 0.31), (0.50, 0.33, 0.19)), ((0.44, 0.28, 0.17), (0.30, 0.18, 0.10)),
                ((0.78, 0.63, 0.45), (0.64, 0.48, 0.31))]
OBJECT_COLOURS = [(0.75, 0.15, 0.12), (0.15, 0.32, 0.62), (0.92, 0.90, 0.86), (0.20, 0.50, 0.32),
                  (0.88, 0.68, 0.20), (0.35, 0.30, 0.42), (0.55, 0.20, 0.35)]


@dataclass
class Background:
    rgb: np.ndarray  # (H, W, 3) float32 sRGB: the background photo before sensor noise
    points: np.ndarray  # (H, W, 3) float32 camera-frame 3D point seen at each pixel
    normals: np.ndarray  # (H, W, 3) float32 camera-frame shading normal at each pixel
    direct: np.ndarray  # (H, W) float32 share (0..1) of each pixel's linear brightness due to the point light


# ------------------------------------------------------------------ procedural noise
def _mix(a, b, t: np.ndarray) -> np.ndarray:
    """Blend colours a, b (3,) by t (N,) -> (N, 3)."""
    return np.asarray(a) + (np.asarray(b) - np.asarray(a)) * t[:, None]


# ------------------------------------------------------------------ textures (camera-frame points in, sRGB out)
def _wall_albedo(rng: np.random.Generator, seed: int, poster: tuple[float, float, float, float]):
    base = np.array(WALL_COLOURS[rng.integers(len(WALL_COLOURS))])
    striped = rng.random() < 0.4
    stripe_w = rng.uniform(0.04, 0.09)
    ink = [np.array(OBJECT_COLOURS[i]) for i in rng.choice(len(OBJECT_COLOURS), 3, replace=False)]
    discs = rng.uniform([0.15, 0.15, 0.08], [0.85, 0.7, 0.2], size=(3, 3))
    x0, x1, y0, y1 = poster

    def albedo(p, face, bary):
        xy = np.stack([p[:, 0], p[:, 1], np.zeros(len(p))], 1)
        blotch, grain = fbm(xy * 6, 1.0, seed=seed), value_noise(xy * 300, seed + 1)
        col = base * ((0.94 + 0.08 * blotch) * (0.97 + 0.05 * grain))[:, None]
        if striped:
            band = 0.5 + 0.5 * np.cos(2 * np.pi * p[:, 0] / stripe_w)
            col *= (0.96 + 0.04 * band)[:, None]
        # the poster: a white-margined print of a gradient sky, hills and discs
        u, v = (p[:, 0] - x0) / (x1 - x0), (p[:, 1] - y0) / (y1 - y0)
        paper = (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
        inner = paper & (u > 0.06) & (u < 0.94) & (v > 0.05) & (v < 0.95)
        col[paper] = np.array([0.93, 0.92, 0.89]) * (0.97 + 0.03 * value_noise(xy[paper] * 400, seed + 2)[:, None])
        if inner.any():
            ui, vi = u[inner], v[inner]
            img = _mix(ink[0] * 0.6 + 0.4, ink[1] * 0.8, vi)
            hills = vi > 0.62 + 0.08 * np.sin(ui * 7 + seed) + 0.05 * fbm(xy[inner] * 20, 1.0, seed=seed + 3)
            img[hills] = ink[2][None] * (0.7 + 0.3 * vi[hills, None])
            for cx, cy, r in discs:
                in_disc = (ui - cx) ** 2 + ((vi - cy) * (y1 - y0) / (x1 - x0)) ** 2 < r**2
                img[in_disc & ~hills] = 0.5 * img[in_disc & ~hills] + 0.5 * np.array([0.97, 0.9, 0.6])
            col[inner] = img
        return np.clip(col, 0, 1)

    return albedo


def _wood_albedo(rng: np.random.Generator, seed: int):
    light, dark = (np.array(c) for c in WOOD_COLOURS[rng.integers(len(WOOD_COLOURS))])
    plank = rng.uniform(0.11, 0.18)
    ring_freq = rng.uniform(60, 90)

    def albedo(p, face, bary):
        # planks run along x; each is cut from a log whose axis is slightly tilted against the board, so the
        # growth rings show as long arches ("cathedrals") and straight grain lines
        k = np.floor(p[:, 2] / plank)
        key = np.stack([k, k, k], 1)
        offset = value_noise(key * 1.7, seed + 7)
        tilt = 0.06 + 0.1 * value_noise(key * 2.3, seed + 8)
        across = p[:, 2] - (k + 0.3 + 0.4 * offset) * plank
        depth = 0.004 + tilt * np.abs(np.sin(0.8 * p[:, 0] + 6 * offset))
        q = np.stack([p[:, 0] * 2, p[:, 2] * 30, k], 1)
        r = np.hypot(across, depth) + 0.004 * fbm(q, 1.0, seed=seed + 5)
        ring = (r * ring_freq + 5 * offset) % 1.0
        late = np.clip((ring - 0.55) / 0.35, 0, 1) ** 1.5  # dark latewood band at the end of each ring
        streak = value_noise(np.stack([p[:, 0] * 6, p[:, 2] * 500, k], 1), seed + 6)
        t = np.clip(0.75 * late + 0.25 * streak, 0, 1)
        col = _mix(light, dark, t) * (0.9 + 0.2 * offset)[:, None]
        seam = np.abs((p[:, 2] / plank) % 1.0 - 0.5) > 0.5 - 0.002 / plank
        col[seam] *= 0.5
        return np.clip(col, 0, 1)

    return albedo


def _flat_albedo(colour, seed: int, grain: float = 0.06, scale: float = 40.0):
    colour = np.asarray(colour)

    def albedo(p, face, bary):
        return np.clip(colour * (1 - grain + 2 * grain * fbm(p * scale, 1.0, 3, seed))[:, None], 0, 1)

    return albedo


# ------------------------------------------------------------------ geometry
def _box(lo, hi) -> trimesh.Trimesh:
    """Axis-aligned box with flat normals (vertices unmerged)."""
    mesh = trimesh.creation.box(bounds=np.array([lo, hi], dtype=np.float64))
    mesh.unmerge_vertices()
    return mesh


def _can(x: float, z: float, table_y: float, radius: float, height: float) -> trimesh.Trimesh:
    """Upright cylinder standing on the table (camera y points down), smooth side, flat lids."""
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=48)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    mesh.apply_translation([x, table_y - height / 2, z])
    return mesh.smooth_shaded


def _room(K: np.ndarray, width: int, height: int, seed: int) -> list[Part]:
    """The background parts, in the camera frame."""
    rng = np.random.default_rng(seed)
    wall_z = rng.uniform(1.1, 1.5)
    table_y = rng.uniform(0.16, 0.24)
    corners = pixel_rays(K, np.array([[0.0, 0.0], [width, height]]))
    half = np.abs(corners[:, :2] / corners[:, 2:]).max(0) * wall_z * 1.3 + 0.1  # frustum at the wall, with margin
    side = rng.choice([-1.0, 1.0])  # the shelf goes on this side, the poster on the other
    pw, ph = rng.uniform(0.22, 0.32), rng.uniform(0.28, 0.4)
    px = -side * rng.uniform(0.25, 0.45)
    py = rng.uniform(-0.45, -0.3)
    poster = (px - pw / 2, px + pw / 2, py - ph / 2, py + ph / 2)
    parts = [
        Part(_box([-half[0], -half[1], wall_z], [half[0], half[1], wall_z + 0.05]),
             _wall_albedo(rng, seed, poster), label=0, specular=0.02, roughness=0.9),
        Part(_box([-half[0], table_y, 0.05], [half[0], table_y + 0.04, wall_z]),
             _wood_albedo(rng, seed + 11), label=0, specular=0.12, roughness=0.45),
    ]
    # a shelf with books
    sx, sy = side * rng.uniform(0.3, 0.5), rng.uniform(-0.32, -0.2)
    parts.append(Part(_box([sx - 0.3, sy, wall_z - 0.2], [sx + 0.3, sy + 0.02, wall_z]),
                      _flat_albedo((0.9, 0.88, 0.84), seed + 12), label=0, specular=0.05, roughness=0.7))
    x = sx - 0.26
    for b in range(int(rng.integers(4, 8))):
        w, h, d = rng.uniform(0.02, 0.045), rng.uniform(0.14, 0.24), rng.uniform(0.12, 0.18)
        colour = OBJECT_COLOURS[rng.integers(len(OBJECT_COLOURS))]
        parts.append(Part(_box([x, sy - h, wall_z - d - 0.01], [x + w, sy, wall_z - 0.01]),
                          _flat_albedo(colour, seed + 20 + b, grain=0.04), label=0, specular=0.08, roughness=0.6))
        x += w + 0.004
    # a cardboard box and a can on the table, away from the centre
    bx, bz = side * rng.uniform(0.35, 0.5), rng.uniform(0.85, min(1.05, wall_z - 0.12))
    bs = rng.uniform(0.08, 0.14, size=3)
    box = _box([bx - bs[0] / 2, table_y - bs[1], bz - bs[2] / 2], [bx + bs[0] / 2, table_y, bz + bs[2] / 2])
    parts.append(Part(box, _flat_albedo((0.62, 0.47, 0.32), seed + 30, grain=0.08), label=0, specular=0.03,
                      roughness=0.8))
    cx, cz = -side * rng.uniform(0.3, 0.45), rng.uniform(0.8, min(1.0, wall_z - 0.1))
    parts.append(Part(_can(cx, cz, table_y, rng.uniform(0.03, 0.045), rng.uniform(0.08, 0.13)),
                      _flat_albedo(OBJECT_COLOURS[rng.integers(len(OBJECT_COLOURS))], seed + 31, grain=0.02),
                      label=0, specular=0.5, roughness=0.3))
    return parts


def make_background(K: np.ndarray, width: int, height: int, light: Light, seed: int = 0) -> Background:
    """Render the empty room for intrinsics ``K`` (3, 3) at ``width`` x ``height`` under ``light``."""
    parts = _room(np.asarray(K, dtype=np.float64), width, height, seed)
    renderer = Renderer(parts, K, width, height, light, background=None, shadow_samples=8)
    uv = np.stack(np.meshgrid(np.arange(width), np.arange(height)), -1).reshape(-1, 2) + 0.5
    dirs = pixel_rays(renderer.K, uv)
    s = renderer.shade_rays([np.eye(4)] * len(parts), np.zeros_like(dirs), dirs, pixels=np.arange(len(dirs)))
    if np.any(s.part_index < 0):
        raise ValueError("background rays missed the room; the intrinsics have an unusually wide field of view")
    total = s.ambient + s.direct
    direct = luminance(s.direct) / np.maximum(luminance(total), 1e-9)
    shape = (height, width)
    return Background(rgb=linear_to_srgb(total).reshape(shape + (3,)).astype(np.float32),
                      points=s.points.reshape(shape + (3,)).astype(np.float32),
                      normals=s.normals.reshape(shape + (3,)).astype(np.float32),
                      direct=np.clip(direct, 0, 1).reshape(shape).astype(np.float32))
