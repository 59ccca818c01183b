"""Objects of the synthetic HOD dataset: the 35 procedural recipes and the mesh-file loader."""

import json
import re
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.ndimage import map_coordinates

import hhor
from hhor.capture.objects import (
    RECIPES,
    ObjectAsset,
    fbm,
    make_object,
    mesh_sdf,
    openness,
    object_vertex_colors,
    sphere,
    value_noise,
)
from hhor.capture.recipes import GT_OBJECTS, SCULPTURES
from hhor.data import SCANS_DIR, scan_names, scan_path

SHARED_OBJECTS = Path(__file__).resolve().parents[1].parent / "shared" / "objects"
PACKAGED_SCANS = [
    "scan_beethoven", "scan_eagle", "scan_jenner", "scan_pan", "scan_rhino",
    "ycb_005_tomato_soup_can", "ycb_007_tuna_fish_can", "ycb_008_pudding_box", "ycb_009_gelatin_box", "ycb_014_lemon",
    "ycb_015_peach", "ycb_016_pear", "ycb_017_orange", "ycb_073-a_lego_duplo",
]  # fmt: skip


@lru_cache(maxsize=None)
def built(name: str) -> ObjectAsset:
    return make_object(f"procedural:{name}")


def surface_samples(asset: ObjectAsset, n: int = 3000, seed: int = 0):
    """(points, face_index, barycentric) of n random surface points."""
    points, faces = trimesh.sample.sample_surface(asset.mesh, n, seed=seed)
    bary = trimesh.triangles.points_to_barycentric(asset.mesh.triangles[faces], points)
    return points, faces, bary


def test_recipe_list():
    assert len(RECIPES) == 35
    assert all(re.fullmatch(r"[a-z][a-z0-9_]*", name) for name in RECIPES)
    assert len(GT_OBJECTS) == 9 and len(SCULPTURES) == 5
    assert set(GT_OBJECTS + SCULPTURES) <= set(RECIPES)
    assert "card" in RECIPES


@pytest.mark.parametrize("name", sorted(RECIPES))
def test_recipe_builds_a_plausible_closed_object(name):
    asset = built(name)
    mesh = asset.mesh
    assert asset.name == name
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1
    assert mesh.volume > 0  # outward normals
    assert 2000 <= len(mesh.faces) <= 40000
    assert 0.01 <= mesh.extents.max() <= 0.25 and mesh.extents.min() >= 0.002
    np.testing.assert_allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-9)
    assert 0.0 <= asset.specular <= 1.0

    points, faces, bary = surface_samples(asset)
    colour = asset.albedo(points, faces, bary)
    assert colour.shape == (len(points), 3) and colour.dtype == np.float32
    assert colour.min() >= 0.0 and colour.max() <= 1.0
    if name in SCULPTURES:
        assert not asset.textured
        assert colour.min() > 0.85 and colour.std(axis=0).max() < 0.01
    else:
        assert asset.textured
        assert colour.std(axis=0).max() > 0.01


def test_named_sizes():
    np.testing.assert_allclose(built("pingpong").mesh.extents, 0.040, atol=0.001)
    thickness, width, length = np.sort(built("card").mesh.extents)
    assert 0.002 - 1e-4 <= thickness <= 0.003
    np.testing.assert_allclose([width, length], [0.054, 0.0856], atol=3e-4)
    for name in SCULPTURES:
        np.testing.assert_allclose(built(name).mesh.extents[2], 0.12, atol=1e-6)
    np.testing.assert_allclose(built("orange").mesh.extents.max(), 0.075, atol=0.002)
    np.testing.assert_allclose(built("bottle").mesh.extents[2], 0.20, atol=0.003)


def test_objects_are_deterministic_for_a_seed():
    a, b, c = (make_object("procedural:orange", seed=s) for s in (3, 3, 4))
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(object_vertex_colors(a), object_vertex_colors(b))
    assert not np.array_equal(object_vertex_colors(a)[:100], object_vertex_colors(c)[:100])


def test_procedural_size_rescales_and_keeps_the_texture():
    big = make_object("procedural:pingpong", size=0.06)
    np.testing.assert_allclose(big.mesh.extents.max(), 0.06, rtol=1e-9)
    np.testing.assert_array_equal(object_vertex_colors(big), object_vertex_colors(built("pingpong")))


def test_noise_is_smooth_bounded_and_seeded():
    p = np.random.default_rng(0).uniform(-3, 3, (5000, 3))
    v = value_noise(p, seed=1)
    assert v.min() >= 0 and v.max() <= 1 and v.std() > 0.1
    np.testing.assert_array_equal(v, value_noise(p, seed=1))
    assert not np.allclose(v, value_noise(p, seed=2))
    step = np.abs(value_noise(p + 1e-3, seed=1) - v).max()
    assert step < 0.01  # continuous
    f = fbm(p * 0.01, 200, seed=3)
    assert f.min() >= 0 and f.max() <= 1


def test_mesh_sdf_sphere_volume_and_bounds_check():
    mesh = mesh_sdf(lambda p: sphere(p, (0, 0, 0), 0.02), (-0.02,) * 3, (0.02,) * 3, 0.001)
    np.testing.assert_allclose(mesh.volume, 4 / 3 * np.pi * 0.02**3, rtol=0.01)
    with pytest.raises(RuntimeError, match="bounds"):
        mesh_sdf(lambda p: sphere(p, (0, 0, 0), 0.02), (-0.01,) * 3, (0.01,) * 3, 0.001)


# ----------------------------------------------------------------------------------------------------
# Mesh files


def texture_lookup(mesh: trimesh.Trimesh, faces, bary) -> np.ndarray:
    """Independent bilinear lookup with scipy (rows top-down: v = 1 is the image's first row)."""
    image = np.asarray(mesh.visual.material.baseColorTexture.convert("RGB"), np.float64) / 255
    uv = np.einsum("nk,nkj->nj", bary, mesh.visual.uv[mesh.faces[faces]])
    h, w = image.shape[:2]
    rows, cols = (1 - uv[:, 1]) * h - 0.5, uv[:, 0] * w - 0.5
    return np.stack([map_coordinates(image[..., c], [rows, cols], order=1, mode="grid-wrap") for c in range(3)], 1)


def test_glb_scan_loads_with_its_texture():
    path = scan_path("scan:ycb_017_orange")
    asset = make_object("scan:ycb_017_orange")
    meta = json.loads((path.parent / "meta.json").read_text())
    assert asset.name == "ycb_017_orange" and asset.textured
    np.testing.assert_allclose(asset.mesh.extents, meta["extents_m"], atol=1e-3)
    np.testing.assert_allclose(asset.mesh.bounds.mean(axis=0), 0.0, atol=1e-9)

    points, faces, bary = surface_samples(asset, 500)
    colour = asset.albedo(points, faces, bary)
    assert colour.dtype == np.float32 and colour.shape == (500, 3)
    np.testing.assert_allclose(colour, texture_lookup(asset.mesh, faces, bary), atol=1e-4)
    assert colour[:, 0].mean() > colour[:, 2].mean() + 0.2  # an orange is orange

    # vertex colours agree with trimesh's own (nearest-texel) uv -> colour conversion
    reference = trimesh.visual.color.uv_to_color(asset.mesh.visual.uv, asset.mesh.visual.material.baseColorTexture)
    diff = np.abs(object_vertex_colors(asset).astype(int) - reference[:, :3].astype(int))
    assert np.median(diff) <= 3


def test_untextured_sculpture_scan_and_size():
    path = scan_path("scan:scan_beethoven")
    asset = make_object(str(path))  # the file itself, by its path, loads like the scan: source
    assert not asset.textured and asset.name == "scan_beethoven"
    colours = object_vertex_colors(asset)
    assert colours.min() > 200 and colours.std(axis=0).max() < 2
    small = make_object(str(path), size=0.05)
    np.testing.assert_allclose(small.mesh.extents.max(), 0.05, rtol=1e-9)
    np.testing.assert_array_equal(object_vertex_colors(small), colours)


def test_packaged_scans_load_from_the_package_from_any_directory(tmp_path, monkeypatch):
    """``scan:<name>`` resolves inside the installed package (no ../shared, whatever the working directory)."""
    monkeypatch.chdir(tmp_path)
    package = Path(hhor.__file__).resolve().parent
    assert scan_names() == PACKAGED_SCANS
    licence = (SCANS_DIR / "LICENSE.md").read_text()
    assert "CC BY 4.0" in licence and "Calli" in licence and "Three D Scans" in licence
    total = 0
    for name in PACKAGED_SCANS:
        path = scan_path(f"scan:{name}")
        assert path.resolve().is_relative_to(package / "data" / "objects") and path.parent.name == name
        meta = json.loads((path.parent / "meta.json").read_text())
        assert meta["name"] == name and ("CC BY 4.0" if name.startswith("ycb_") else "without copyright") in meta["license"]
        total += path.stat().st_size
        asset = make_object(f"scan:{name}")
        assert asset.name == name and asset.textured == name.startswith("ycb_")
        np.testing.assert_allclose(asset.mesh.extents, meta["extents_m"], atol=1e-3)
        assert len(asset.mesh.faces) == meta["faces"]
        assert 0.02 < asset.mesh.extents.max() < 0.15  # hand-sized
    assert total < 11e6  # about 10 MB in the package


@pytest.mark.skipif(not SHARED_OBJECTS.is_dir(), reason="../shared is absent (only the provenance check needs it)")
def test_packaged_scans_are_the_shared_ones():
    for name in PACKAGED_SCANS:
        for file in ("model.glb", "meta.json"):
            assert (SCANS_DIR / name / file).read_bytes() == (SHARED_OBJECTS / name / file).read_bytes(), (name, file)


def test_unknown_scan_names_the_known_ones():
    for source in ("scan:ycb_999_nothing", "scan:", "scan:../objects", "scan:ycb_017_orange/model.glb"):
        with pytest.raises(ValueError, match=r"no packaged scan .*known: .*ycb_017_orange"):
            make_object(source)


def test_vertex_coloured_ply_round_trips(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    colours = np.random.default_rng(0).integers(0, 256, (len(mesh.vertices), 3), dtype=np.uint8)
    mesh.visual.vertex_colors = np.column_stack([colours, np.full(len(colours), 255, np.uint8)])
    folder = tmp_path / "ball42"
    folder.mkdir()
    mesh.export(folder / "gt_mesh.ply")
    asset = make_object(str(folder / "gt_mesh.ply"))
    assert asset.name == "ball42" and asset.textured
    np.testing.assert_array_equal(object_vertex_colors(asset), colours)


def test_plain_mesh_is_light_grey(tmp_path):
    path = tmp_path / "block.obj"
    trimesh.creation.box((0.05, 0.03, 0.02)).export(path)
    asset = make_object(str(path))
    assert not asset.textured and asset.name == "block"
    np.testing.assert_allclose(object_vertex_colors(asset), round(0.8 * 255), atol=1)


def test_bad_inputs_name_the_file_and_the_problem(tmp_path):
    missing = tmp_path / "nothing.glb"
    with pytest.raises(FileNotFoundError, match="nothing.glb"):
        make_object(str(missing))

    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    with pytest.raises(ValueError, match="garbage.ply"):
        make_object(str(garbage))

    points = tmp_path / "points.ply"
    trimesh.PointCloud(np.random.default_rng(0).random((50, 3)) * 0.05).export(points)
    with pytest.raises(ValueError, match="points.ply.*no triangles"):
        make_object(str(points))

    with pytest.raises(ValueError, match="spoon.*known: .*orange"):
        make_object("procedural:spoon")

    millimetres = tmp_path / "box_mm.ply"
    trimesh.creation.box((80.0, 50.0, 20.0)).export(millimetres)
    with pytest.raises(ValueError, match="box_mm.ply.*size="):
        make_object(str(millimetres))
    assert make_object(str(millimetres), size=0.08).mesh.extents.max() == pytest.approx(0.08)

    with pytest.raises(ValueError, match="box_mm.ply.*size=3"):
        make_object(str(millimetres), size=3.0)
    with pytest.raises(ValueError, match="pingpong.*size=-1"):
        make_object("procedural:pingpong", size=-1)


def test_degenerate_mesh_sources_are_refused_and_open_ones_warned(tmp_path, capsys):
    single = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], [[0, 1, 2]])
    single.export(tmp_path / "triangle.ply")
    with pytest.raises(ValueError, match=r"triangle.ply: 1 faces, too few"):
        make_object(str(tmp_path / "triangle.ply"))
    plane = trimesh.creation.box(extents=[0.1, 0.1, 1e-5])
    plane.export(tmp_path / "plane.ply")
    with pytest.raises(ValueError, match=r"plane.ply: the mesh has no volume"):
        make_object(str(tmp_path / "plane.ply"))
    sphere = trimesh.creation.icosphere(3, radius=0.05)
    hemisphere = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.triangles_center[:, 2] > 0])
    hemisphere.export(tmp_path / "hemisphere.ply")
    make_object(str(tmp_path / "hemisphere.ply"))
    assert "hemisphere.ply: WARNING: the mesh is open" in capsys.readouterr().err
    sphere.export(tmp_path / "sphere.ply")
    make_object(str(tmp_path / "sphere.ply"))
    assert "open" not in capsys.readouterr().err
    assert openness(sphere) == 0 and 2.5 < openness(hemisphere) < 3.2
