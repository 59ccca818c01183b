"""Objects of the synthetic HOD dataset: procedural recipes and mesh files, with their albedo.

An :class:`ObjectAsset` is a mesh in metres, in the object's own frame (origin at the centre of the
axis-aligned bounding box, z up for the procedural recipes), plus an albedo function that gives the
sRGB colour of any surface point. ``make_object("scan:ycb_017_orange")`` loads one of the real scans shipped
in the package (``hhor/data/objects/<name>/model.glb``, see :mod:`hhor.data`; found from any working
directory); ``make_object("procedural:orange")`` builds one of the 35 :data:`RECIPES` (see
:mod:`hhor.capture.recipes`); ``make_object("scan.glb")`` loads a file (textured via UVs, vertex-coloured or
plain).

This module also holds the helpers the recipes share: value noise, signed-distance primitives and
smooth unions, a marching-cubes mesher and a lathe (surface of revolution).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pymeshlab
import trimesh
from scipy.ndimage import map_coordinates, zoom

from hhor.capture.noise import fbm, hash01, value_noise  # noqa: F401  (re-exported for the recipes)
from hhor.data import SCAN_PREFIX, scan_path
from skimage.measure import marching_cubes

AlbedoFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
ColourFn = Callable[[np.ndarray], np.ndarray]
SdfFn = Callable[[np.ndarray], np.ndarray]

MIN_EXTENT, MAX_EXTENT = 0.01, 0.60  # plausible longest extent of a hand-held object (m)
PLAIN_GREY = 0.8
_GENERIC_STEMS = {"model", "mesh", "scene", "textured", "gt_mesh"}


@dataclass
class ObjectAsset:
    """A hand-held object: mesh (metres, bbox-centred frame) and appearance."""

    name: str
    mesh: trimesh.Trimesh
    albedo: AlbedoFn  # (points (N,3), face_index (N,), barycentric (N,3)) -> (N,3) float32 sRGB in [0,1]
    specular: float  # 0..1 strength of a highlight
    textured: bool  # False for white, textureless sculptures and untextured files


def __getattr__(name: str):
    """Lazy ``RECIPES`` (the recipes module imports the helpers below)."""
    if name == "RECIPES":
        from hhor.capture.recipes import RECIPES

        return RECIPES
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def make_object(source: str | os.PathLike, seed: int = 0, size: float | None = None) -> ObjectAsset:
    """Load a packaged scan ``scan:<name>``, build ``procedural:<recipe>`` or load a mesh file (OBJ/PLY/GLB/GLTF/...).

    ``size`` rescales so the longest bounding-box extent is ``size`` metres; otherwise files are taken
    as metres. Raises FileNotFoundError / ValueError naming the source and the problem.
    """
    source = os.fspath(source)
    if source.startswith("procedural:"):
        from hhor.capture.recipes import RECIPES

        recipe = source.split(":", 1)[1]
        if recipe not in RECIPES:
            raise ValueError(f"{source}: unknown procedural recipe {recipe!r}; known: {', '.join(sorted(RECIPES))}")
        asset = RECIPES[recipe](seed)
    elif source.startswith(SCAN_PREFIX):
        asset = _load_file(scan_path(source))
    else:
        asset = _load_file(Path(source))
    if size is not None:
        if not MIN_EXTENT <= size <= MAX_EXTENT:
            raise ValueError(f"{source}: size={size!r} m is implausible for a hand-held object "
                             f"(expected {MIN_EXTENT}-{MAX_EXTENT} m, the longest extent in metres)")
        return _rescaled(asset, size / float(asset.mesh.extents.max()))
    longest = float(asset.mesh.extents.max())
    if not MIN_EXTENT <= longest <= MAX_EXTENT:
        raise ValueError(
            f"{source}: longest extent {longest:.4g} m is implausible for a hand-held object "
            f"(expected {MIN_EXTENT}-{MAX_EXTENT} m); if the file is not in metres pass size=<longest extent in m>"
        )
    return asset


def object_vertex_colors(asset: ObjectAsset) -> np.ndarray:
    """(V,3) uint8 albedo at the mesh vertices (each evaluated on one face that uses it)."""
    mesh = asset.mesh
    first = np.zeros(len(mesh.vertices), np.int64)  # unreferenced vertices use face 0
    used, where = np.unique(mesh.faces.ravel(), return_index=True)
    first[used] = where
    face_index, corner = first // 3, first % 3
    bary = np.eye(3)[corner]
    colours = asset.albedo(np.asarray(mesh.vertices), face_index, bary)
    return np.round(np.clip(colours, 0.0, 1.0) * 255).astype(np.uint8)


# ----------------------------------------------------------------------------------------------------
# Mesh files


def _load_file(path: Path) -> ObjectAsset:
    """Load a mesh file into a bbox-centred asset whose albedo follows the file's texture or colours."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such mesh file")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as err:  # trimesh raises many types on corrupt input
        raise ValueError(f"{path}: cannot read mesh ({type(err).__name__}: {err})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path}: file holds no triangles")
    if not np.isfinite(mesh.vertices).all():
        raise ValueError(f"{path}: vertex coordinates are not finite")
    check_solid(mesh, str(path))
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    name = path.parent.name if path.stem in _GENERIC_STEMS else path.stem
    albedo, textured = _file_albedo(mesh)
    return ObjectAsset(name, mesh, albedo, specular=0.2 if textured else 0.05, textured=textured)


MIN_FACES = 4  # a tetrahedron
MIN_THICKNESS = 1e-2  # smallest / largest extent below which a mesh has no volume to reconstruct
MAX_OPENNESS = 0.5  # boundary length / sqrt(area) above which a mesh is open (a hemisphere: 2.9; a scan's pinholes: < 0.1)


def openness(mesh: trimesh.Trimesh) -> float:
    """Total length of the boundary edges (shared by one face, after merging coincident vertices) over ``√area``:
    0 for a closed surface, small for a scan's pinholes, about 2.9 for a hemisphere."""
    g = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    g.merge_vertices(merge_tex=True, merge_norm=True)
    edges, count = np.unique(g.edges_sorted, axis=0, return_counts=True)
    boundary = edges[count == 1]
    length = np.linalg.norm(g.vertices[boundary[:, 0]] - g.vertices[boundary[:, 1]], axis=1).sum()
    return float(length / np.sqrt(g.area)) if g.area > 0 else float("inf")


def check_solid(mesh: trimesh.Trimesh, where: str) -> None:
    """Refuse a mesh source with too few faces or no volume (ValueError naming ``where``); warn on stderr when it is
    open, since its holes are part of the ground truth a reconstruction is scored against."""
    if len(mesh.faces) < MIN_FACES:
        raise ValueError(f"{where}: {len(mesh.faces)} faces, too few for an object (at least {MIN_FACES})")
    extents = np.sort(mesh.extents)
    if not extents[0] > MIN_THICKNESS * extents[-1]:
        raise ValueError(f"{where}: the mesh has no volume (extents {np.round(extents, 4).tolist()} m): a flat "
                         "surface cannot be a held object")
    opening = openness(mesh)
    if opening > MAX_OPENNESS:
        print(f"{where}: WARNING: the mesh is open (boundary length {opening:.2f} x sqrt(area)); the reconstruction "
              "will be closed where it is not, and scored against it as it is", file=sys.stderr)


def _file_albedo(mesh: trimesh.Trimesh) -> tuple[AlbedoFn, bool]:
    """Albedo of a loaded mesh: UV texture, vertex/face colours, a material colour or plain grey."""
    visual = mesh.visual
    faces = np.asarray(mesh.faces)
    if visual.kind == "texture":
        material = visual.material
        image = getattr(material, "baseColorTexture", None)  # PBR (glTF)
        if image is None:
            image = getattr(material, "image", None)  # SimpleMaterial (OBJ/MTL)
        if image is not None and visual.uv is not None:
            # glTF baseColorFactor is ignored: trimesh writes its default diffuse (0.4) there.
            return _texture_albedo(np.asarray(visual.uv, np.float64), faces, image), True
        return _uniform(np.asarray(material.main_color[:3]) / 255.0), False
    if visual.kind == "vertex":
        vc = np.asarray(visual.vertex_colors[:, :3], np.float32) / 255.0

        def albedo(points, face_index, bary):
            return np.einsum("nk,nkc->nc", bary, vc[faces[face_index]]).astype(np.float32)

        return albedo, bool(vc.std(axis=0).max() > 0.02)
    if visual.kind == "face":
        fc = np.asarray(visual.face_colors[:, :3], np.float32) / 255.0
        return (lambda points, face_index, bary: fc[face_index]), bool(fc.std(axis=0).max() > 0.02)
    return _uniform(np.full(3, PLAIN_GREY)), False


def _texture_albedo(uv: np.ndarray, faces: np.ndarray, image) -> AlbedoFn:
    """Barycentric UV interpolation then bilinear, wrapping texture lookup (uv (0,0) = bottom-left)."""
    tex = np.asarray(image.convert("RGB"), np.float32) / 255.0  # (H,W,3)
    h, w = tex.shape[:2]

    def albedo(points, face_index, bary):
        fuv = np.einsum("nk,nkj->nj", bary, uv[faces[face_index]])
        x, y = fuv[:, 0] * w - 0.5, (1.0 - fuv[:, 1]) * h - 0.5
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = (x - x0)[:, None], (y - y0)[:, None]
        x0, y0 = x0.astype(np.int64) % w, y0.astype(np.int64) % h
        x1, y1 = (x0 + 1) % w, (y0 + 1) % h
        top = tex[y0, x0] * (1 - fx) + tex[y0, x1] * fx
        bottom = tex[y1, x0] * (1 - fx) + tex[y1, x1] * fx
        return (top * (1 - fy) + bottom * fy).astype(np.float32)

    return albedo


def _uniform(colour: np.ndarray) -> AlbedoFn:
    colour = np.asarray(colour, np.float32)
    return lambda points, face_index, bary: np.broadcast_to(colour, (len(points), 3)).copy()


def _rescaled(asset: ObjectAsset, scale: float) -> ObjectAsset:
    """Scale about the (bbox-centre) origin; the albedo keeps following the surface."""
    mesh = asset.mesh.copy()
    mesh.apply_scale(scale)
    inner = asset.albedo
    return ObjectAsset(
        asset.name, mesh, lambda p, f, b: inner(np.asarray(p) / scale, f, b), asset.specular, asset.textured
    )


# ----------------------------------------------------------------------------------------------------
# Helpers shared by the procedural recipes: noise, colours, signed distances, meshing


def rgb(hex_colour: str) -> np.ndarray:
    """'#rrggbb' -> (3,) float sRGB."""
    h = hex_colour.lstrip("#")
    return np.array([int(h[i : i + 2], 16) for i in (0, 2, 4)]) / 255.0


def lerp(c0, c1, t: np.ndarray) -> np.ndarray:
    """Blend colours or (N,3) colour arrays by t (N,) -> (N,3)."""
    t = np.clip(np.asarray(t, np.float64), 0, 1)[:, None]
    return np.asarray(c0) * (1 - t) + np.asarray(c1) * t


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0, 1)
    return t * t * (3 - 2 * t)


def glyphs(u: np.ndarray, v: np.ndarray, cell: tuple[float, float], seed: int = 0) -> np.ndarray:
    """Text-like mask (N,) bool on 2-D surface coordinates (m): rows of random blocky characters."""
    cu, cv = u / cell[0], v / cell[1]
    iu, iv = np.floor(cu).astype(np.int64), np.floor(cv).astype(np.int64)
    fu, fv = cu - iu, cv - iv
    sub = np.stack([iu, iv, np.floor(fu * 3), np.floor(fv * 4)], 1).astype(np.int64)
    on = hash01(sub, seed) < 0.55
    gap = hash01(np.stack([iu, iv], 1), seed + 7) < 0.18  # spaces between words
    return on & ~gap & (fu > 0.12) & (fu < 0.88) & (fv > 0.15) & (fv < 0.85)


def norm(q: np.ndarray) -> np.ndarray:
    """Row norms of (N,k) -> (N,) (faster than np.linalg.norm on tall arrays)."""
    return np.sqrt(np.einsum("ij,ij->i", q, q))


def sphere(p: np.ndarray, c, r: float) -> np.ndarray:
    return norm(p - np.asarray(c)) - r


def ellipsoid(p: np.ndarray, c, radii) -> np.ndarray:
    """Approximate signed distance to an axis-aligned ellipsoid (Quilez)."""
    q = p - np.asarray(c)
    radii = np.asarray(radii, np.float64)
    k0 = norm(q / radii)
    k1 = norm(q / radii**2)
    return k0 * (k0 - 1) / np.maximum(k1, 1e-12)


def round_box(p: np.ndarray, c, half, r: float = 0.0) -> np.ndarray:
    """Box of half extents ``half`` centred at ``c`` with edges rounded by ``r``."""
    q = np.abs(p - np.asarray(c)) - (np.asarray(half) - r)
    return norm(np.maximum(q, 0)) + np.minimum(q.max(axis=1), 0) - r


def round_cone(p: np.ndarray, a, b, ra: float, rb: float) -> np.ndarray:
    """Tapered capsule from a (radius ra) to b (radius rb); ra == rb is a capsule (Quilez)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    ba, pa = b - a, p - a
    l2, rr = ba @ ba, ra - rb
    a2 = l2 - rr * rr
    y = pa @ ba
    z = y - l2
    x2 = norm(pa * l2 - np.outer(y, ba)) ** 2
    y2, z2 = y * y * l2, z * z * l2
    k = np.sign(rr) * rr * rr * x2
    return np.where(
        np.sign(z) * a2 * z2 > k,
        np.sqrt(x2 + z2) / l2 - rb,
        np.where(np.sign(y) * a2 * y2 < k, np.sqrt(x2 + y2) / l2 - ra, (np.sqrt(x2 * a2 / l2) + y * rr) / l2 - ra),
    )


def cylinder(p: np.ndarray, c, r: float, half_h: float, axis: int = 2, rounding: float = 0.0) -> np.ndarray:
    """Capped cylinder along ``axis`` with half height ``half_h``, edges rounded by ``rounding``."""
    q = p - np.asarray(c)
    radial = norm(np.delete(q, axis, axis=1))
    d = np.stack([radial - (r - rounding), np.abs(q[:, axis]) - (half_h - rounding)], 1)
    return norm(np.maximum(d, 0)) + np.minimum(d.max(axis=1), 0) - rounding


def torus(p: np.ndarray, c, big_r: float, small_r: float, axis: int = 2) -> np.ndarray:
    """Torus around ``axis`` through ``c``."""
    q = p - np.asarray(c)
    radial = norm(np.delete(q, axis, axis=1))
    return np.hypot(radial - big_r, q[:, axis]) - small_r


def smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Smooth union (polynomial smooth-min) with blend radius k (m); k == 0 is a hard union."""
    if k <= 0:
        return np.minimum(a, b)
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0, 1)
    return b * (1 - h) + a * h - k * h * (1 - h)


def union(k: float, *ds: np.ndarray) -> np.ndarray:
    """Smooth union of several distances."""
    out = ds[0]
    for d in ds[1:]:
        out = smin(out, d, k)
    return out


def subtract(a: np.ndarray, b: np.ndarray, k: float = 0.0) -> np.ndarray:
    """a minus b, smoothed by k."""
    return -smin(-a, b, k)


def within(p: np.ndarray, centre, radius: float, sdf: SdfFn) -> np.ndarray:
    """Evaluate ``sdf`` (of a shape inside the ball (centre, radius)) only at points in that ball.

    Outside, the distance to the ball is returned: a lower bound, exact enough for unions.
    """
    out = norm(p - np.asarray(centre)) - radius
    inside = out < 0.005
    out[inside] = sdf(p[inside])
    return out


def rotate(p: np.ndarray, pivot, axis: str, degrees: float) -> np.ndarray:
    """Points expressed in a frame rotated by ``degrees`` about ``axis`` ('x'|'y'|'z') through pivot.

    Evaluating a shape at ``rotate(p, ...)`` rotates the shape by -degrees about that axis.
    """
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    q = p - np.asarray(pivot)
    out = q.copy()
    out[:, i] = c * q[:, i] - s * q[:, j]
    out[:, j] = s * q[:, i] + c * q[:, j]
    return out + np.asarray(pivot)


def polygon_sdf(poly: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Signed distance of (N,2) points to a closed simple polygon (M,2), negative inside (Quilez)."""
    d = np.sum((q - poly[0]) ** 2, axis=1)
    sign = np.ones(len(q))
    for i in range(len(poly)):
        vi, vj = poly[i], poly[i - 1]
        e, w = vj - vi, q - vi
        b = w - np.outer(np.clip(w @ e / (e @ e), 0, 1), e)
        d = np.minimum(d, np.sum(b * b, axis=1))
        c1, c2 = q[:, 1] >= vi[1], q[:, 1] < vj[1]
        c3 = e[0] * w[:, 1] > e[1] * w[:, 0]
        sign[(c1 & c2 & c3) | (~c1 & ~c2 & ~c3)] *= -1
    return sign * np.sqrt(d)


def lathe(profile) -> SdfFn:
    """Solid of revolution about z of a closed (r, z) profile polygon (M,2) -> SDF of (N,3) points.

    The 2-D distance is tabulated once on a fine (r, z) grid (span/400) and interpolated.
    """
    poly = np.asarray(profile, np.float64)
    span = np.ptp(poly, axis=0).max()
    margin = 0.1 * span + 0.004
    lo = np.array([0.0, poly[:, 1].min() - margin])
    hi = np.array([poly[:, 0].max() + margin, poly[:, 1].max() + margin])
    n = np.ceil((hi - lo) / (span / 400)).astype(int) + 1
    rr, zz = np.meshgrid(*(np.linspace(lo[i], hi[i], n[i]) for i in range(2)), indexing="ij")
    table = polygon_sdf(poly, np.stack([rr.ravel(), zz.ravel()], 1)).reshape(n)
    step = (hi - lo) / (n - 1)

    def sdf(p):
        rz = np.stack([np.hypot(p[:, 0], p[:, 1]), p[:, 2]], 0)
        return map_coordinates(table, (rz - lo[:, None]) / step[:, None], order=1, mode="nearest")

    return sdf


def sample_sdf(sdf: SdfFn, lo: np.ndarray, pitch: np.ndarray, cells: np.ndarray, levels: int = 3) -> np.ndarray:
    """Grid of ``sdf`` at ``lo + index * pitch``, (cells + 1) nodes per axis (cells divisible by 2**levels).

    Coarse to fine: each level is interpolated from the one above and evaluated exactly only within
    two cell diagonals of the surface, so far-away values are estimates with the right sign.
    """
    stride = 2**levels
    n = cells // stride + 1
    index = np.stack(np.meshgrid(*(np.arange(k) for k in n), indexing="ij"), -1).reshape(-1, 3)
    d = sdf(lo + index * pitch * stride).reshape(n)
    while stride > 1:
        stride //= 2
        d = zoom(d, (2 * n - 1) / n, order=1, grid_mode=False)
        n = 2 * n - 1
        near = np.argwhere(np.abs(d) < 2 * np.sqrt(3) * stride * pitch.max())
        d[tuple(near.T)] = sdf(lo + near * pitch * stride)
    return d


def mesh_sdf(sdf: SdfFn, lo, hi, pitch, max_faces: int = 40000) -> trimesh.Trimesh:
    """Mesh the zero level set of ``sdf`` inside the box [lo, hi] (m) with marching cubes.

    ``pitch`` is a scalar or per-axis (3,) cell size (m). Returns one watertight, outward-facing
    component, decimated (topology-preserving quadric collapse) to at most ``max_faces`` faces.
    """
    pitch = np.broadcast_to(np.asarray(pitch, np.float64), (3,))
    lo, hi = np.asarray(lo, np.float64) - 2 * pitch, np.asarray(hi, np.float64) + 2 * pitch
    cells = 8 * np.ceil((hi - lo) / pitch / 8).astype(int)
    d = sample_sdf(sdf, lo, pitch, cells)
    eps = 1e-3 * pitch.min()  # keep vertices off grid nodes: no zero-length edges
    d = np.where(np.abs(d) < eps, eps, d)
    coords = [lo[i] + pitch[i] * np.arange(cells[i] + 1) for i in range(3)]
    for axis, side in np.ndindex(3, 2):  # a positive shell (checked exactly) closes the surface
        face = list(coords)
        face[axis] = coords[axis][[-side]]
        exact = sdf(np.stack(np.meshgrid(*face, indexing="ij"), -1).reshape(-1, 3))
        if exact.min() < pitch[axis]:
            raise RuntimeError(f"procedural shape reaches the meshing bounds along {'xyz'[axis]}")
        index = [slice(None)] * 3
        index[axis] = [-side]
        d[tuple(index)] = exact.reshape(d[tuple(index)].shape) + pitch[axis]
    verts, faces, _, _ = marching_cubes(d, 0.0, spacing=tuple(pitch), gradient_direction="ascent")
    mesh = trimesh.Trimesh(verts + lo, faces, process=False)
    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, len(mesh.faces))
    if labels.max() > 0:  # drop specks (e.g. from noise); a shape in several real pieces is a bug
        sizes = np.bincount(labels)
        if np.sort(sizes)[-2] > 0.01 * len(faces):
            raise RuntimeError(f"procedural shape falls apart into pieces of {sorted(sizes)[::-1][:4]} faces")
        mesh.update_faces(labels == sizes.argmax())
        mesh.remove_unreferenced_vertices()
    if len(mesh.faces) > max_faces:
        mesh = _decimate(mesh, int(0.75 * max_faces))
    mesh.fix_normals()
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise RuntimeError("procedural mesh is not a closed, consistently oriented surface")
    return mesh


def _decimate(mesh: trimesh.Trimesh, target: int) -> trimesh.Trimesh:
    """Quadric edge collapse (MeshLab), run at unit scale: metre-sized coordinates make it jagged."""
    scale = 1.0 / mesh.extents.max()
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(mesh.vertices) * scale, np.asarray(mesh.faces)))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=target, preservetopology=True)
    out = ms.current_mesh()
    return trimesh.Trimesh(out.vertex_matrix() / scale, out.face_matrix(), process=False)


def procedural_asset(
    name: str, mesh: trimesh.Trimesh, colour: ColourFn, specular: float, textured: bool = True
) -> ObjectAsset:
    """Centre a built mesh on its bbox and wrap a colour-of-point function (build frame) as albedo."""
    offset = mesh.bounds.mean(axis=0)
    mesh.apply_translation(-offset)

    def albedo(points, face_index, bary):
        return np.clip(colour(np.asarray(points, np.float64) + offset), 0, 1).astype(np.float32)

    return ObjectAsset(name, mesh, albedo, specular, textured)
