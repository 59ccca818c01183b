"""CPU ray-cast renderer for rigid textured parts in front of a static background.

Each part (hand, forearm, object) keeps one Embree BVH, built once in the part's own frame; every frame the rays
are moved into each part's frame by the inverse of its pose, so nothing is rebuilt. Only pixels inside the padded
projected bounding box of a part are traced against it. Shading is in linear RGB:

``L = a * ambient * hemi(n) + vis * intensity * (a * wrap(n.l) + specular * (s + 8) / (8 pi) * (n.h)^s * max(n.l, 0))``

with ``a`` the albedo (sRGB converted to linear), ``n`` the smooth shading normal (barycentric interpolation of the
vertex normals), ``wrap(x) = clip((x + w) / (1 + w), 0, 1)^1.5`` a wrapped Lambert term (the shadow side of skin is
not black and fades out smoothly, with no terminator line on coarse meshes), ``hemi`` a sky/ground fill,
``s = 2 / roughness^4 - 2`` the Blinn-Phong exponent and ``vis`` the fraction of shadow rays that reach the light
(a sphere of ``Light.radius``; one ray when it is 0). No distance falloff.
The static background is shaded once (:mod:`hhor.capture.background`); per frame, shadow rays from its points
against the foreground parts remove their share of direct light.

:func:`apply_sensor` turns a rendered float image into a camera's uint8 image (blur, vignetting, noise); the same
function makes the background photo and every video frame, each with its own noise draw.

Internally vectors are stored as (3, N) arrays (NumPy is several times faster on them than on (N, 3)); the public
API takes and returns (N, 3).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh
from scipy.spatial.transform import Rotation

from hhor.camera import pixel_rays, project, transform_points

AlbedoFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""albedo(points (N, 3) in the part's local frame, face_index (N,) int, barycentric (N, 3)) -> (N, 3) sRGB in [0, 1]."""

WRAP = 0.35  # wrapped-Lambert width
SKY = np.array([1.0, 1.0, 1.04])  # hemisphere fill colour for normals pointing up (camera -y)
GROUND = np.array([0.5, 0.47, 0.44])  # ... and pointing down
SHADOW_OFFSET = 5e-4  # metres; shadow-ray origins are pushed off the surface by this along the normal
BOX_PAD = 2  # pixels around each part's projected bounding box
EDGE_DEPTH = 0.01  # metres; a depth step this large between neighbours is a silhouette
AA_OFFSETS = np.array([[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]])  # 2x2 silhouette supersampling


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] (any shape) -> linear."""
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear values (any shape, clipped to [0, 1]) -> sRGB encoding."""
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def luminance(c: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of linear RGB (..., 3) -> (...)."""
    return c @ np.array([0.2126, 0.7152, 0.0722], dtype=c.dtype)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot of (3, N) arrays -> (N,)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of (3, N) arrays -> (3, N)."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _unit(a: np.ndarray) -> np.ndarray:
    """Normalise the columns of a (3, N) array."""
    return a / np.maximum(np.sqrt(_dot(a, a)), 1e-12)


@dataclass
class Part:
    """A rigid part: a mesh in its local frame, a texture, a semantic label and a material."""

    mesh: trimesh.Trimesh
    albedo: AlbedoFn
    label: int  # written to the label map (e.g. 1 hand, 2 object, 3 forearm); 0 means background
    specular: float = 0.2  # highlight strength 0..1
    roughness: float = 0.5  # 0 (mirror-like highlight) .. 1 (broad)

    def __post_init__(self):
        if not isinstance(self.mesh, trimesh.Trimesh) or len(self.mesh.faces) == 0:
            raise ValueError("Part.mesh must be a trimesh.Trimesh with at least one face")
        if not callable(self.albedo):
            raise ValueError("Part.albedo must be callable (points, face_index, barycentric) -> (N, 3)")
        if not 0 <= int(self.label) <= 255:
            raise ValueError(f"Part.label must be in 0..255, got {self.label}")
        if not 0.0 <= self.specular <= 1.0 or not 0.0 < self.roughness <= 1.0:
            raise ValueError(f"Part needs specular in [0, 1] and roughness in (0, 1], "
                             f"got {self.specular}, {self.roughness}")


@dataclass
class Light:
    """A point (or small spherical) light in the camera frame plus an ambient/hemisphere fill."""

    position: np.ndarray  # (3,) metres, camera frame (e.g. up-left-front of the subject)
    intensity: float = 1.0
    ambient: float = 0.25
    radius: float = 0.0  # metres; > 0 gives soft shadows (up to Renderer.shadow_samples rays per point)

    def __post_init__(self):
        self.position = np.asarray(self.position, dtype=np.float64)
        if self.position.shape != (3,) or not np.all(np.isfinite(self.position)):
            raise ValueError(f"Light.position must be a finite (3,) vector, got {self.position!r}")
        if self.intensity < 0 or self.ambient < 0 or self.radius < 0:
            raise ValueError("Light intensity, ambient and radius must be >= 0")


@dataclass
class RenderResult:
    rgb: np.ndarray  # (H, W, 3) float32 sRGB in [0, 1]
    label: np.ndarray  # (H, W) uint8: Part.label of the visible part, 0 for background
    depth: np.ndarray  # (H, W) float32 camera z of the visible surface, inf for background
    part_index: np.ndarray  # (H, W) int16 index into the parts list, -1 for background


@dataclass
class Shading:
    """Per-ray surface and radiance, from :meth:`Renderer.shade_rays`; misses have part -1 and zeros."""

    part_index: np.ndarray  # (N,) int, -1 for a miss
    t: np.ndarray  # (N,) distance along the (unit) ray, inf for a miss
    points: np.ndarray  # (N, 3) camera-frame hit points
    normals: np.ndarray  # (N, 3) camera-frame shading normals, facing the ray origin
    ambient: np.ndarray  # (N, 3) linear radiance from the fill light
    direct: np.ndarray  # (N, 3) linear radiance from the point light, after shadowing


class _PartBVH:
    """Embree scene of one mesh in its local frame, shifted to its box centre for float32 precision.

    Triangle data are kept as (3, F) arrays of shifted local coordinates.
    """

    def __init__(self, mesh: trimesh.Trimesh):
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int64)
        lo, hi = v.min(0), v.max(0)
        self.center = (lo + hi) / 2
        self.radius = float(np.linalg.norm(v - self.center, axis=1).max())
        self.corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        vs = v - self.center
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self.scene, vertices=vs.astype(np.float32), indices=f.astype(np.int32))
        self.verts = [np.ascontiguousarray(vs[f[:, k]].T) for k in range(3)]  # corner k of every face, (3, F)
        self.edge1, self.edge2 = self.verts[1] - self.verts[0], self.verts[2] - self.verts[0]
        self.face_normals = np.ascontiguousarray(np.asarray(mesh.face_normals, dtype=np.float64).T)
        vn = np.asarray(mesh.vertex_normals, dtype=np.float64)
        self.corner_normals = [np.ascontiguousarray(vn[f[:, k]].T) for k in range(3)]

    def shift(self, T: np.ndarray) -> np.ndarray:
        """Camera-frame position (3,) of the shifted local origin for pose ``T``."""
        return T[:3, :3] @ self.center + T[:3, 3]

    def to_local(self, T: np.ndarray, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame rays, origins (3, M) or (3, 1) shared, dirs (3, M) -> contiguous (M, 3) float32 shifted
        local-frame rays for Embree, for pose ``T`` (local -> camera)."""
        R = T[:3, :3].astype(np.float32)
        o = (origins - self.shift(T).astype(np.float32)[:, None]).T @ R
        d = dirs.T @ R
        return np.ascontiguousarray(np.broadcast_to(o, d.shape), np.float32), np.ascontiguousarray(d, np.float32)

    def intersect(self, o: np.ndarray, d: np.ndarray):
        """Nearest hits of shifted local rays (M, 3) -> (ray index, face, t, u, v) of the rays that hit."""
        prim = self.scene.run(o, d)
        idx = np.flatnonzero(prim >= 0)
        face = prim[idx].astype(np.int64)
        # Moller-Trumbore on the hit triangles, in float64, for t and the barycentric coordinates
        oo, dd = np.ascontiguousarray(o[idx].T, np.float64), np.ascontiguousarray(d[idx].T, np.float64)
        e1, e2 = self.edge1[:, face], self.edge2[:, face]
        p = _cross(dd, e2)
        det = _dot(e1, p)
        inv = 1.0 / np.where(np.abs(det) < 1e-20, 1e-20, det)
        s = oo - self.verts[0][:, face]
        u = _dot(s, p) * inv
        q = _cross(s, e1)
        v = _dot(dd, q) * inv
        t = _dot(e2, q) * inv
        return idx, face, t, np.clip(u, 0, 1), np.clip(v, 0, 1)

    def occluded(self, o: np.ndarray, d: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """Whether shifted local rays (M, 3) hit anything closer than ``dist`` (M,) -> (M,) bool."""
        return self.scene.run(o, d, dists=np.ascontiguousarray(dist, dtype=np.float32), query="OCCLUDED") != -1


def _light_pattern(radius: float, samples: int, patterns: int = 256) -> np.ndarray:
    """Offsets (samples, 3, patterns) float32 from the light centre: well-spread points (a Fibonacci sphere of
    0.75 radius) under random rotations; shadow rays from point i use pattern i % patterns."""
    if samples == 1:
        return np.zeros((1, 3, 1), np.float32)
    k = np.arange(samples) + 0.5
    z = 1 - 2 * k / samples
    phi = np.pi * (1 + 5**0.5) * k
    base = np.stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z], 1) * 0.75 * radius
    rot = Rotation.random(patterns, random_state=0).as_matrix()  # (P, 3, 3)
    return np.einsum("pij,sj->sip", rot, base).astype(np.float32)


@dataclass
class _Hits:
    t: np.ndarray  # (M,) inf for misses
    part: np.ndarray  # (M,) -1 for misses
    face: np.ndarray  # (M,)
    u: np.ndarray  # (M,) barycentric weight of corner 1
    v: np.ndarray  # (M,) barycentric weight of corner 2


@dataclass
class _Surface:
    """Shaded hits, all (3, n): camera-frame points and shading normals, linear fill and direct radiance."""

    points: np.ndarray
    normals: np.ndarray
    ambient: np.ndarray
    direct: np.ndarray


@dataclass
class _Stats:
    seconds: dict = field(default_factory=dict)
    rays: dict = field(default_factory=dict)

    def time(self, key: str, start: float) -> float:
        """Add the time since ``start`` to ``key``; returns now."""
        now = time.perf_counter()
        self.seconds[key] = self.seconds.get(key, 0.0) + now - start
        return now

    def count(self, key: str, n: int) -> None:
        self.rays[key] = self.rays.get(key, 0) + int(n)


class Renderer:
    """Renders rigid parts at per-frame poses over a static :class:`~hhor.capture.background.Background`.

    Args:
        parts: the foreground parts; ``render(poses)`` takes one local->camera pose per part, in this order.
        K: (3, 3) intrinsics; width, height: image size in pixels.
        light: the light (camera frame).
        background: the static background photo with its geometry, made for the same K, size and light
            (:func:`~hhor.capture.background.make_background`), or None for black and no received shadows.
        shadow_samples: shadow rays per shaded point in penumbrae when ``light.radius > 0``.
        antialias: 2x2 supersample the pixels on silhouettes (labels and depth stay from the centre sample).

    After each ``render``, ``last_timings`` holds its seconds per stage ('primary', 'shading', 'shadows',
    'antialias' (its own shading and shadows included), 'total') and ``last_ray_counts`` the rays handed to Embree
    ('primary', 'shadow', 'antialias'; one ray against one part counts once).
    """

    def __init__(self, parts: list[Part], K: np.ndarray, width: int, height: int, light: Light,
                 background=None, shadow_samples: int = 4, antialias: bool = True):
        if not parts or not all(isinstance(p, Part) for p in parts):
            raise ValueError("Renderer needs a non-empty list of Part")
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must be (3, 3), got {K.shape}")
        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"image size must be positive, got {width}x{height}")
        if shadow_samples < 1:
            raise ValueError("shadow_samples must be >= 1")
        self.parts, self.K, self.width, self.height = list(parts), K, int(width), int(height)
        self.light, self.shadow_samples, self.antialias = light, int(shadow_samples), antialias
        self._bvh = [_PartBVH(p.mesh) for p in self.parts]
        self._labels = np.array([p.label for p in self.parts], np.uint8)
        self._light_pattern = _light_pattern(light.radius, self.shadow_samples if light.radius > 0 else 1)
        self._dirs = self._pixel_dirs(np.arange(self.width * self.height))  # (3, H*W)
        self.background = background
        if background is not None:
            shape = (self.height, self.width)
            for name, want in (("rgb", shape + (3,)), ("points", shape + (3,)), ("normals", shape + (3,)),
                               ("direct", shape)):
                if np.shape(getattr(background, name)) != want:
                    raise ValueError(f"background.{name} is {np.shape(getattr(background, name))}, the renderer "
                                     f"needs {want}")
            soa = lambda a: np.ascontiguousarray(a.reshape(-1, 3).T, np.float32)  # noqa: E731
            self._bg_srgb, self._bg_points, self._bg_normals = (soa(a) for a in (background.rgb, background.points,
                                                                                 background.normals))
            self._bg_lin = srgb_to_linear(self._bg_srgb).astype(np.float32)
            self._bg_direct = background.direct.reshape(-1).astype(np.float32)
            to_bg = self._bg_points - light.position.astype(np.float32)[:, None]
            self._bg_dist = np.sqrt(_dot(to_bg, to_bg))
            self._bg_from_light = to_bg / np.maximum(self._bg_dist, 1e-9)
        self.last_timings: dict[str, float] = {}
        self.last_ray_counts: dict[str, int] = {}
        self._stats = _Stats()

    # ---------------------------------------------------------------- public API
    def render(self, poses: list[np.ndarray]) -> RenderResult:
        """Render one frame; ``poses[i]`` (4, 4) maps parts[i]'s local frame to the camera frame."""
        poses = self._check_poses(poses)
        self._stats, t0 = _Stats(), time.perf_counter()
        H, W = self.height, self.width
        rgb = self._bg_srgb.copy() if self.background is not None else np.zeros((3, H * W), np.float32)
        label = np.zeros(H * W, np.uint8)
        depth = np.full(H * W, np.inf, np.float32)
        part_index = np.full(H * W, -1, np.int16)
        bg_factor = None
        if self.background is not None:
            bg_factor = self._background_shadow(poses)
            changed = np.flatnonzero(bg_factor < 1)
            rgb[:, changed] = linear_to_srgb(self._bg_lin[:, changed] * bg_factor[changed])
        rects = [self._rect(bvh, T) for bvh, T in zip(self._bvh, poses)]
        live = [r for r in rects if r is not None]
        if live:
            # pixels of the union box, and each part's own box as indices into them
            r0, c0 = min(r[0] for r in live), min(r[2] for r in live)
            r1, c1 = max(r[1] for r in live), max(r[3] for r in live)
            pix = (np.arange(r0, r1)[:, None] * W + np.arange(c0, c1)[None]).ravel()
            subsets = [np.zeros(0, np.int64) if r is None else
                       ((np.arange(r[0], r[1]) - r0)[:, None] * (c1 - c0) + (np.arange(r[2], r[3]) - c0)[None]).ravel()
                       for r in rects]
            dirs = self._dirs[:, pix]
            start = time.perf_counter()
            hits = self._trace(poses, np.zeros((3, 1), np.float32), dirs, subsets, "primary")
            self._stats.time("primary", start)
            sel = np.flatnonzero(hits.part >= 0)
            fg = pix[sel]
            surf = self._shade(poses, dirs[:, sel], hits, sel, fg)
            rgb[:, fg] = linear_to_srgb(surf.ambient + surf.direct)
            part_index[fg] = hits.part[sel]
            label[fg] = self._labels[hits.part[sel]]
            depth[fg] = hits.t[sel] * dirs[2, sel]
            if self.antialias:
                start = time.perf_counter()
                edge = self._silhouette(part_index, depth, r0, r1, c0, c1)
                rgb[:, edge] = linear_to_srgb(self._supersample(poses, edge, bg_factor))
                self._stats.time("antialias", start)
        self._stats.time("total", t0)
        self.last_timings, self.last_ray_counts = self._stats.seconds, self._stats.rays
        return RenderResult(rgb=np.ascontiguousarray(rgb.reshape(3, H, W).transpose(1, 2, 0), np.float32),
                            label=label.reshape(H, W), depth=depth.reshape(H, W), part_index=part_index.reshape(H, W))

    def first_hit(self, poses: list[np.ndarray], origins: np.ndarray, directions: np.ndarray):
        """Nearest hit over all parts of camera-frame rays ``origins``, ``directions`` (N, 3).

        Directions are normalised here. Returns ``t`` (N,) float64 distance in metres (inf for a miss) and
        ``part_index`` (N,) int64 (-1 for a miss).
        """
        poses = self._check_poses(poses)
        origins, dirs = self._check_rays(origins, directions)
        hits = self._trace(poses, origins, dirs, [None] * len(self.parts))
        return hits.t, hits.part

    def shade_rays(self, poses: list[np.ndarray], origins: np.ndarray, directions: np.ndarray,
                   pixels: np.ndarray | None = None) -> Shading:
        """Trace and shade arbitrary camera-frame rays (N, 3) against the parts (shadows from all parts).

        ``pixels`` (N,): optional distinct flat pixel indices (row * width + col) of the rays; with them a soft
        light is sampled adaptively (full samples only in penumbrae, found in image space).
        """
        poses = self._check_poses(poses)
        origins, dirs = self._check_rays(origins, directions)
        hits = self._trace(poses, origins, dirs, [None] * len(self.parts))
        sel = np.flatnonzero(hits.part >= 0)
        if pixels is not None:
            pixels = np.asarray(pixels, dtype=np.int64)
            if pixels.shape != (dirs.shape[1],) or pixels.min() < 0 or pixels.max() >= self.width * self.height:
                raise ValueError("pixels must be (N,) flat indices into the image")
            pixels = pixels[sel]
        surf = self._shade(poses, dirs[:, sel], hits, sel, pixels)
        n = dirs.shape[1]
        out = Shading(part_index=hits.part, t=hits.t, points=np.zeros((n, 3)), normals=np.zeros((n, 3)),
                      ambient=np.zeros((n, 3)), direct=np.zeros((n, 3)))
        for name in ("points", "normals", "ambient", "direct"):
            getattr(out, name)[sel] = getattr(surf, name).T
        return out

    # ---------------------------------------------------------------- checks
    def _check_poses(self, poses) -> list[np.ndarray]:
        if len(poses) != len(self.parts):
            raise ValueError(f"got {len(poses)} poses for {len(self.parts)} parts")
        out = []
        for i, T in enumerate(poses):
            T = np.asarray(T, dtype=np.float64)
            if T.shape != (4, 4):
                raise ValueError(f"poses[{i}] must be (4, 4), got {T.shape}")
            R = T[:3, :3]
            if (not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1])
                    or not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0):
                raise ValueError(f"poses[{i}] is not a rigid transform (rotation + translation)")
            out.append(T)
        return out

    @staticmethod
    def _check_rays(origins, directions) -> tuple[np.ndarray, np.ndarray]:
        """Public (N, 3) rays -> (3, N) float32 origins and unit directions."""
        o = np.asarray(origins, dtype=np.float32)
        d = np.asarray(directions, dtype=np.float32)
        if o.ndim != 2 or o.shape[1] != 3 or o.shape != d.shape:
            raise ValueError(f"origins and directions must both be (N, 3), got {o.shape} and {d.shape}")
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        if not np.all(norm > 0) or not np.all(np.isfinite(o)):
            raise ValueError("ray directions must be non-zero and origins finite")
        return np.ascontiguousarray(o.T), np.ascontiguousarray((d / norm).T)

    # ---------------------------------------------------------------- tracing
    def _pixel_dirs(self, pix: np.ndarray, offsets: np.ndarray = np.zeros((1, 2))) -> np.ndarray:
        """Unit camera rays (3, len(offsets) * n) through flat pixels ``pix`` (n,) shifted by sub-pixel
        ``offsets`` (k, 2), offset-major."""
        uv = np.stack([pix % self.width, pix // self.width], 1) + 0.5
        return np.ascontiguousarray(pixel_rays(self.K, (uv[None] + offsets[:, None]).reshape(-1, 2)).T, np.float32)

    def _rect(self, bvh: _PartBVH, T: np.ndarray):
        """Padded pixel box (r0, r1, c0, c1) of a part's projected bounding box, or None when off-screen."""
        corners = transform_points(T, bvh.corners)
        z = corners[:, 2]
        if np.all(z <= 1e-6):
            return None
        if np.any(z <= 1e-6):
            return 0, self.height, 0, self.width
        uv = project(corners, self.K)
        c0, r0 = np.floor(uv.min(0)).astype(int) - BOX_PAD
        c1, r1 = np.ceil(uv.max(0)).astype(int) + BOX_PAD
        r0, r1 = max(r0, 0), min(r1, self.height)
        c0, c1 = max(c0, 0), min(c1, self.width)
        return (r0, r1, c0, c1) if r0 < r1 and c0 < c1 else None

    def _trace(self, poses, origins, dirs, subsets, kind: str = "query") -> _Hits:
        """Nearest hit of rays over all parts: origins (3, M) or (3, 1) shared, dirs (3, M).

        ``subsets[j]`` limits part j to some rays (None: all); ``kind`` names the ray count in the statistics.
        """
        m = dirs.shape[1]
        hits = _Hits(t=np.full(m, np.inf), part=np.full(m, -1, np.int64), face=np.zeros(m, np.int64),
                     u=np.zeros(m), v=np.zeros(m))
        for j, (bvh, T, sub) in enumerate(zip(self._bvh, poses, subsets)):
            rays = np.arange(m) if sub is None else sub
            if len(rays) == 0:
                continue
            self._stats.count(kind, len(rays))
            o, d = bvh.to_local(T, origins if origins.shape[1] == 1 else origins[:, rays], dirs[:, rays])
            idx, face, t, u, v = bvh.intersect(o, d)
            ray = rays[idx]
            nearer = t < hits.t[ray]
            ray = ray[nearer]
            hits.t[ray], hits.part[ray], hits.face[ray] = t[nearer], j, face[nearer]
            hits.u[ray], hits.v[ray] = u[nearer], v[nearer]
        return hits

    def _cones(self, poses, from_light: np.ndarray, dist: np.ndarray) -> list[np.ndarray]:
        """Which points may be shadowed by each part, from their unit directions (3, N) and distances (N,) as seen
        from the light centre -> one (N,) bool mask per part.

        A conservative cone with its apex at the light centre holds each part's bounding sphere, its umbra and its
        penumbra; only points inside it, and beyond the sphere's near side, get shadow rays against that part.
        """
        big = self.light.radius
        masks = []
        for bvh, T in zip(self._bvh, poses):
            w = bvh.shift(T) - self.light.position
            dw, r = float(np.linalg.norm(w)), bvh.radius * 1.001 + 1e-6
            if dw - big - r <= 1e-6:
                masks.append(np.ones(len(dist), bool))
                continue
            half = np.arcsin(min(1.0, r / (dw - big))) + 2 * np.arcsin(min(1.0, big / (dw - big - r)))
            inside = _dot((w / dw).astype(np.float32)[:, None], from_light) >= np.cos(min(half, np.pi))
            masks.append(inside & (dist > dw - r))
        return masks

    def _visibility(self, poses, origins, exclude, cones, pixels=None) -> np.ndarray:
        """Fraction of shadow rays from ``origins`` (3, n) that reach the light unblocked by the parts -> (n,).

        ``exclude`` (n,) names a part a point's rays may not hit (its own part, on its side facing away from the
        light; -1 for none); ``cones`` are the per-part candidate masks from :meth:`_cones`. With ``pixels`` (n,)
        (distinct flat pixel indices of the points) a soft light is sampled adaptively: one ray per point, and
        the other samples only where a 5x5 pixel neighbourhood has both lit and blocked points (the penumbra).
        """
        pattern = self._light_pattern[:, :, np.arange(origins.shape[1]) % self._light_pattern.shape[2]]
        s = len(pattern)
        if pixels is None or s == 1:
            return self._unblocked(poses, origins, pattern, exclude, cones).mean(0)
        first = self._unblocked(poses, origins, pattern[:1], exclude, cones)[0]
        lit, blocked = (np.zeros(self.height * self.width, np.uint8) for _ in range(2))
        lit[pixels], blocked[pixels] = first, ~first
        kernel = np.ones((5, 5), np.uint8)
        near = [cv2.dilate(m.reshape(self.height, self.width), kernel).reshape(-1)[pixels] for m in (lit, blocked)]
        refine = np.flatnonzero(near[0] & near[1])
        vis = first.astype(np.float64)
        if len(refine):
            rest = self._unblocked(poses, origins[:, refine], pattern[1:, :, refine], exclude[refine],
                                   [c[refine] for c in cones])
            vis[refine] = (first[refine] + rest.sum(0)) / s
        return vis

    def _unblocked(self, poses, origins, offsets, exclude, cones) -> np.ndarray:
        """Whether rays from ``origins`` (3, n) to the light points ``offsets`` (S, 3, n) are free -> (S, n) bool."""
        s, n = len(offsets), origins.shape[1]
        o = np.tile(origins.astype(np.float32), (1, s))  # (3, S * n), sample-major
        d = offsets.transpose(1, 0, 2).reshape(3, -1) + self.light.position.astype(np.float32)[:, None] - o
        dist = np.sqrt(_dot(d, d))
        d /= np.maximum(dist, 1e-12)
        blocked = np.zeros(s * n, bool)
        for j, cone in enumerate(cones):
            rays = np.flatnonzero(np.tile(cone & (exclude != j), s) & ~blocked)
            if len(rays):
                self._stats.count("shadow", len(rays))
                lo, ld = self._bvh[j].to_local(poses[j], o[:, rays], d[:, rays])
                blocked[rays[self._bvh[j].occluded(lo, ld, dist[rays])]] = True
        return ~blocked.reshape(s, n)

    # ---------------------------------------------------------------- shading
    def _shade(self, poses, dirs, hits: _Hits, sel, pixels=None) -> _Surface:
        """Shade the hit rays ``sel`` (n,) whose unit directions are ``dirs`` (3, n).

        ``pixels`` (n,): distinct flat pixel indices of the rays, for adaptive soft shadows (see :meth:`_visibility`).
        """
        start = time.perf_counter()
        n = len(sel)
        part, face, u, v = hits.part[sel], hits.face[sel], hits.u[sel], hits.v[sel]
        bary = np.stack([1 - u - v, u, v])  # (3, n)
        albedo, normal, geo, point, lift = (np.zeros((3, n)) for _ in range(5))
        spec, shin = np.zeros(n), np.zeros(n)
        for j in np.unique(part):
            m = np.flatnonzero(part == j)
            bvh, T, pt = self._bvh[j], poses[j], self.parts[j]
            f, b = face[m], bary[:, m]
            R, shift = T[:3, :3], bvh.shift(T)[:, None]
            corners = [c[:, f] for c in bvh.verts]
            p = b[0] * corners[0] + b[1] * corners[1] + b[2] * corners[2]
            ng = bvh.face_normals[:, f]
            sign = np.where(_dot(R @ ng, dirs[:, m]) > 0, -1.0, 1.0)  # face the viewer: flip back faces
            cn = [c[:, f] * sign for c in bvh.corner_normals]
            # shadow-terminator fix (Hanika 2021): lift the point onto the corners' vertex-normal tangent planes
            lifted = p - sum(b[k] * np.minimum(_dot(p - corners[k], cn[k]), 0) * cn[k] for k in range(3))
            albedo[:, m] = self._albedo(j, (p + bvh.center[:, None]).T, f, b.T).T
            normal[:, m] = R @ (b[0] * cn[0] + b[1] * cn[1] + b[2] * cn[2])
            geo[:, m] = R @ (ng * sign)
            point[:, m] = R @ p + shift
            lift[:, m] = R @ lifted + shift
            spec[m] = pt.specular
            shin[m] = 2 / max(pt.roughness**2, 0.02) ** 2 - 2
        view = -dirs.astype(np.float64)
        normal = _unit(normal)
        normal = _unit(normal + np.maximum(0.05 - _dot(normal, view), 0) * view)  # silhouettes: stay visible
        to_light = _unit(self.light.position[:, None] - point)
        lit_side = _dot(geo, to_light) >= 0
        start = self._stats.time("shading", start)
        origin = lift + np.where(lit_side, SHADOW_OFFSET, -SHADOW_OFFSET) * geo
        vis = self._visibility(poses, origin, np.where(lit_side, -1, part), self._shadow_cones(poses, origin), pixels)
        start = self._stats.time("shadows", start)
        ndl = _dot(normal, to_light)
        ndh = np.maximum(_dot(normal, _unit(to_light + view)), 0)
        highlight = spec * (shin + 8) / (8 * np.pi) * ndh**shin * np.maximum(ndl, 0)
        wrap = np.clip((ndl + WRAP) / (1 + WRAP), 0, 1) ** 1.5
        hemi = GROUND[:, None] + (SKY - GROUND)[:, None] * (0.5 - 0.5 * normal[1])
        ambient = albedo * self.light.ambient * hemi
        direct = (albedo * wrap + highlight) * (self.light.intensity * vis)
        self._stats.time("shading", start)
        return _Surface(points=point, normals=normal, ambient=ambient, direct=direct)

    def _shadow_cones(self, poses, points) -> list[np.ndarray]:
        """:meth:`_cones` for camera-frame points (3, n)."""
        to_p = points.astype(np.float32) - self.light.position.astype(np.float32)[:, None]
        dist = np.sqrt(_dot(to_p, to_p))
        return self._cones(poses, to_p / np.maximum(dist, 1e-12), dist)

    def _albedo(self, j: int, points, faces, bary) -> np.ndarray:
        a = np.asarray(self.parts[j].albedo(points, faces, bary), dtype=np.float64)
        if a.shape != (len(points), 3):
            raise ValueError(f"parts[{j}].albedo returned shape {a.shape}, expected {(len(points), 3)}")
        return srgb_to_linear(a)

    # ---------------------------------------------------------------- background and silhouettes
    def _background_shadow(self, poses) -> np.ndarray:
        """Per-pixel factor (H*W,) on the background's linear colour from the shadows the parts cast on it."""
        start = time.perf_counter()
        factor = np.ones(self._bg_points.shape[1], np.float32)
        cones = self._cones(poses, self._bg_from_light, self._bg_dist)
        idx = np.flatnonzero(np.logical_or.reduce(cones) & (self._bg_direct > 0))
        if len(idx):
            origin = self._bg_points[:, idx] + self._bg_normals[:, idx] * SHADOW_OFFSET
            vis = self._visibility(poses, origin, np.full(len(idx), -1), [c[idx] for c in cones], idx)
            factor[idx] = 1 - self._bg_direct[idx] * (1 - vis)
        self._stats.time("shadows", start)
        return factor

    def _silhouette(self, part_index, depth, r0, r1, c0, c1) -> np.ndarray:
        """Flat indices of the pixels in box [r0, r1) x [c0, c1) on a silhouette: their part differs from a
        4-neighbour's, or their depth by more than ``EDGE_DEPTH`` (a finger over the palm)."""
        part = part_index.reshape(self.height, self.width)[r0:r1, c0:c1]
        z = depth.reshape(self.height, self.width)[r0:r1, c0:c1]
        edge = np.zeros(part.shape, bool)
        with np.errstate(invalid="ignore"):  # inf - inf between background pixels
            dx = (part[:, 1:] != part[:, :-1]) | (np.abs(z[:, 1:] - z[:, :-1]) > EDGE_DEPTH)
            dy = (part[1:] != part[:-1]) | (np.abs(z[1:] - z[:-1]) > EDGE_DEPTH)
        edge[:, 1:] |= dx
        edge[:, :-1] |= dx
        edge[1:] |= dy
        edge[:-1] |= dy
        rr, cc = np.nonzero(edge)
        return (rr + r0) * self.width + cc + c0

    def _supersample(self, poses, pix, bg_factor) -> np.ndarray:
        """Mean linear colour (3, n) of 2x2 sub-pixel rays through flat pixels ``pix`` (n,)."""
        dirs = self._pixel_dirs(pix, AA_OFFSETS)  # (3, 4 n)
        hits = self._trace(poses, np.zeros((3, 1), np.float32), dirs, [None] * len(self.parts), "antialias")
        sel = np.flatnonzero(hits.part >= 0)
        colour = np.zeros((3, dirs.shape[1]))
        if self.background is not None:
            bg_pix = np.tile(pix, len(AA_OFFSETS))
            colour[:] = self._bg_lin[:, bg_pix] * bg_factor[bg_pix]
        surf = self._shade(poses, dirs[:, sel], hits, sel)
        colour[:, sel] = surf.ambient + surf.direct
        return colour.reshape(3, len(AA_OFFSETS), -1).mean(1)


# ---------------------------------------------------------------- sensor
def apply_sensor(rgb: np.ndarray, rng: np.random.Generator, noise_sigma: float = 0.01, shot_noise: float = 0.02,
                 blur_sigma: float = 0.5, vignette: float = 0.2) -> np.ndarray:
    """Rendered sRGB float image (H, W, 3) in [0, 1] -> uint8 (H, W, 3) camera image.

    Per pixel and channel: Gaussian blur of ``blur_sigma`` px, gain ``1 - vignette * r^2`` (``r`` the distance to
    the image centre over the half-diagonal), then Gaussian noise of standard deviation
    ``sqrt(noise_sigma^2 + shot_noise^2 * x)`` (read + photon noise), rounding to 0..255.
    """
    x = np.asarray(rgb, dtype=np.float32)
    if x.ndim != 3 or x.shape[2] != 3:
        raise ValueError(f"rgb must be (H, W, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("rgb has non-finite values")
    if min(noise_sigma, shot_noise, blur_sigma, vignette) < 0:
        raise ValueError("sensor parameters must be >= 0")
    h, w = x.shape[:2]
    if blur_sigma > 0:
        x = cv2.GaussianBlur(x, (0, 0), blur_sigma, borderType=cv2.BORDER_REFLECT)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx + 0.5 - w / 2) ** 2 + (yy + 0.5 - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    x = np.clip(x, 0, 1) * (1 - vignette * r2)[..., None]
    sigma = np.sqrt(noise_sigma**2 + shot_noise**2 * x)
    x = x + sigma * rng.standard_normal(x.shape, dtype=np.float32)
    return np.clip(np.rint(x * 255), 0, 255).astype(np.uint8)
