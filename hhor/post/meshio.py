"""Mesh files: reading (PLY with a per-vertex ``label``, OBJ, GLB scenes) and atomic writing of meshes and JSON.

trimesh does not turn custom PLY vertex properties into ``vertex_attributes`` when it reads a file; it keeps the
raw elements in ``metadata['_ply_raw']``. :func:`load_mesh` reads ``label`` from there (loading with
``process=False`` so the vertex order, and thus the label of each vertex, is the file's) and stores it as
``mesh.vertex_attributes['label']`` (V,) uint8.

Every writer goes through a hidden temporary file next to the target and ``os.replace``, so an interrupted run
never leaves a complete-looking output.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable

import numpy as np
import trimesh

MESH_SUFFIXES = (".ply", ".obj", ".glb", ".gltf", ".off", ".stl")


def _partial(path: Path) -> Path:
    return path.with_name(f".{path.stem}.partial{path.suffix}")


def _ply_vertex_property(mesh: trimesh.Trimesh, name: str) -> np.ndarray | None:
    """A custom per-vertex PLY property kept by trimesh's loader in ``metadata['_ply_raw']`` -> (V,) or None."""
    raw = mesh.metadata.get("_ply_raw") if isinstance(mesh.metadata, dict) else None
    if not raw or "vertex" not in raw:
        return None
    data = raw["vertex"].get("data")
    if isinstance(data, np.ndarray) and data.dtype.names and name in data.dtype.names:
        return np.asarray(data[name]).reshape(-1)
    if isinstance(data, dict) and name in data:
        return np.asarray(data[name]).reshape(-1)
    return None


def load_mesh(path: str | Path, require_label: bool = False, what: str = "mesh") -> trimesh.Trimesh:
    """Read a triangle mesh file (.ply/.obj/.glb/...; a scene is concatenated into one mesh) without processing.

    With a PLY ``label`` vertex property it is returned as ``vertex_attributes['label']`` (V,) uint8.
    Raises ValueError naming the file when it is missing, unreadable, not a triangle mesh, has no faces, or
    (``require_label``) has no per-vertex ``label``.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what} file {path} does not exist")
    if path.stat().st_size == 0:
        raise ValueError(f"{what} file {path} is empty")
    try:
        loaded = trimesh.load(path, process=False)
    except Exception as err:  # trimesh raises many kinds of errors on corrupt files
        raise ValueError(f"cannot read {what} file {path}: {type(err).__name__}: {err}") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] if loaded.geometry else []
        if not geoms:
            raise ValueError(f"{what} file {path} holds no triangle mesh")
        mesh = trimesh.util.concatenate(geoms) if len(geoms) > 1 else geoms[0]
    elif isinstance(loaded, trimesh.Trimesh):
        mesh = loaded
    else:
        raise ValueError(f"{what} file {path} holds a {type(loaded).__name__}, not a triangle mesh")
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        raise ValueError(f"{what} file {path} has no faces ({len(mesh.vertices)} vertices, {len(mesh.faces)} faces)")
    if not np.isfinite(mesh.vertices).all():
        raise ValueError(f"{what} file {path} has non-finite vertex coordinates")
    label = _ply_vertex_property(mesh, "label")
    if label is not None:
        if len(label) != len(mesh.vertices):
            raise ValueError(f"{what} file {path}: 'label' has {len(label)} values for {len(mesh.vertices)} vertices")
        mesh.vertex_attributes["label"] = label.astype(np.uint8)
    elif require_label:
        raise ValueError(f"{what} file {path} has no per-vertex 'label' property (1 hand, 2 object); "
                         "expected the output of hhor.neus.mesh.extract_mesh")
    return mesh


def write_mesh(mesh: trimesh.Trimesh, path: str | Path) -> None:
    """Export ``mesh`` (format from the suffix) atomically; vertex attributes are written as PLY properties."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _partial(path)
    try:
        mesh.export(tmp, file_type=path.suffix.lstrip(".").lower())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def transform_mesh_file(in_path: str | Path, out_path: str | Path, preview_jpg: str | Path,
                        step: Callable[[trimesh.Trimesh], tuple[trimesh.Trimesh, dict]],
                        preview: Callable[[trimesh.Trimesh, trimesh.Trimesh, dict], np.ndarray],
                        verb: str, **load_kwargs) -> dict:
    """Read ``in_path`` (:func:`load_mesh` with ``load_kwargs``), apply ``step`` -> (mesh, info), write the preview
    picture and the mesh atomically; returns ``info``. A ValueError of ``step`` becomes "cannot <verb> <file>: ..."."""
    from hhor.video import write_image

    mesh = load_mesh(in_path, **load_kwargs)
    try:
        out, info = step(mesh)
    except ValueError as err:
        raise ValueError(f"cannot {verb} {in_path}: {err}") from None
    write_image(preview_jpg, preview(mesh, out, info))
    write_mesh(out, out_path)
    return info


def write_json(data: Any, path: str | Path) -> None:
    """Write ``data`` as indented JSON atomically (NaN is written as null)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _partial(path)
    try:
        tmp.write_text(json.dumps(to_jsonable(data), indent=1, allow_nan=False))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def to_jsonable(x: Any) -> Any:
    """NumPy scalars/arrays -> Python; non-finite floats -> None."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return x
