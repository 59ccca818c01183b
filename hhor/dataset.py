"""The objects sheet (``config/objects.tsv``): one row per object of a dataset.

Columns: ``id`` (slug used in paths), ``name``, ``subset`` (daily | sculpture), ``has_gt`` (true | false),
``source``. A source is one of

* ``scan:<name>`` — one of the real scans shipped in the package (``hhor/data/objects/<name>/model.glb``, see
  :mod:`hhor.data`; e.g. ``scan:ycb_017_orange``, ``scan:scan_beethoven``); a synthetic capture is rendered from
  it. It resolves inside the installed package, so it works from any working directory. The default sheet's 14
  objects with GT are these scans;
* ``procedural:<recipe>`` — a built-in procedural object (:mod:`hhor.capture.recipes`); a synthetic capture is
  rendered from it;
* a mesh file (``.obj``, ``.ply``, ``.glb``, ``.gltf``) — a synthetic capture is rendered from that mesh;
* a directory — a real capture (``video.mp4|MOV``, ``bg.jpg|png``, optional ``gt_mesh.*``), used as is;
* a video file (``.mp4``, ``.mov``, ``.avi``, ``.mkv``, ``.m4v``) — a real capture of that video alone: no
  background photo (it is estimated from the video, :mod:`hhor.frames`) and no ground truth.

An optional column ``overrides`` changes config values for that object only, as ``section.key=value`` entries
separated by ``;`` (values in YAML), e.g. ``neus.iterations=2000; masks.grow_px=40``. The ``dataset`` section is
global and cannot be overridden per object.

Relative paths are taken from the working directory (the project root when run by Snakemake).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pandas as pd
import yaml

from hhor.config import ConfigError, stage_config
from hhor.data import SCAN_PREFIX, scan_path

COLUMNS = ("id", "name", "subset", "has_gt", "source")  # required; ``overrides`` is optional
SUBSETS = ("daily", "sculpture")
MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".off", ".stl")
VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".m4v")
_ID = re.compile(r"^[a-z0-9][a-z0-9_]*$")


def source_kind(source: str) -> str:
    """``'scan'``, ``'procedural'``, ``'mesh'``, ``'video'`` or ``'capture'`` for a source string (module docstring)."""
    if source.startswith(SCAN_PREFIX):
        return "scan"
    if source.startswith("procedural:"):
        return "procedural"
    if Path(source).suffix.lower() in MESH_SUFFIXES:
        return "mesh"
    if Path(source).suffix.lower() in VIDEO_SUFFIXES:
        return "video"
    return "capture"


def is_synthetic(source: str) -> bool:
    """Whether the object's capture is rendered by the synthetic generator."""
    return source_kind(source) not in ("capture", "video")


def source_exists(source: str) -> bool:
    """Whether the file or directory a mesh, video or capture source names is there (scans and recipes are)."""
    kind = source_kind(source)
    return kind in ("scan", "procedural") or (Path(source).is_dir() if kind == "capture" else Path(source).is_file())


def load_objects_sheet(path: str | Path, skip_missing: bool = False) -> pd.DataFrame:
    """Read and check an objects sheet; returns a DataFrame indexed by ``id``.

    Raises ValueError naming the file, the row and the problem (missing column, bad id, duplicate id,
    unknown subset, has_gt not true/false, unknown packaged scan, missing mesh file, video or capture directory,
    a video source with has_gt true). With ``skip_missing`` the rows whose mesh, video or capture is not there are
    left out, with a warning on stderr naming them, instead.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"objects sheet {path} does not exist")
    df = pd.read_csv(path, sep="\t", dtype=str, comment="#").fillna("")
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"objects sheet {path} lacks column(s) {', '.join(missing)} (needs {', '.join(COLUMNS)})")
    if skip_missing:
        absent = ~df["source"].map(source_exists)
        if absent.any():
            print(f"objects sheet {path}: left out (dataset.skip_missing) {', '.join(df['id'][absent])}: "
                  f"{', '.join(df['source'][absent])} not found", file=sys.stderr)
        df = df[~absent].reset_index(drop=True)
    for line, row in zip(range(2, len(df) + 2), df.itertuples()):
        where = f"objects sheet {path}, line {line} ({row.id!r})"
        if not _ID.match(row.id):
            raise ValueError(f"{where}: id must be a lowercase slug (letters, digits, _)")
        if row.subset not in SUBSETS:
            raise ValueError(f"{where}: subset must be one of {', '.join(SUBSETS)}, got {row.subset!r}")
        if row.has_gt.lower() not in ("true", "false"):
            raise ValueError(f"{where}: has_gt must be true or false, got {row.has_gt!r}")
        parse_overrides(getattr(row, "overrides", ""), where)
        kind = source_kind(row.source)
        if kind == "scan":
            try:
                scan_path(row.source)
            except ValueError as err:
                raise ValueError(f"{where}: {err}") from None
        if kind == "mesh" and not Path(row.source).is_file():
            raise ValueError(f"{where}: mesh file {row.source} does not exist")
        if kind == "video" and not Path(row.source).is_file():
            raise ValueError(f"{where}: video {row.source} does not exist")
        if kind == "video" and row.has_gt.lower() == "true":
            raise ValueError(f"{where}: a video source has no ground truth (has_gt must be false); put the video, "
                             "its background photo and gt_mesh.* in a capture directory instead")
        if kind == "capture" and not Path(row.source).is_dir():
            raise ValueError(f"{where}: source {row.source!r} is neither scan:<name>, procedural:<recipe>, a mesh file nor a capture directory")
    dup = df["id"][df["id"].duplicated()].tolist()
    if dup:
        raise ValueError(f"objects sheet {path}: duplicate id(s) {', '.join(dup)}")
    df["has_gt"] = df["has_gt"].str.lower() == "true"
    if "overrides" not in df.columns:
        df["overrides"] = ""
    return df.set_index("id", drop=False)


def parse_overrides(text: str, where: str = "overrides") -> dict[str, dict]:
    """``'neus.iterations=2000; masks.grow_px=40'`` -> ``{'neus': {'iterations': 2000}, 'masks': {'grow_px': 40}}``.

    Each key and value is checked against the typed config (:mod:`hhor.config`); a bad entry raises ValueError
    starting with ``where``.
    """
    result: dict[str, dict] = {}
    for entry in filter(None, (e.strip() for e in (text or "").split(";"))):
        key, sep, value = entry.partition("=")
        name, dot, field = key.strip().partition(".")
        if not sep or not dot or not field:
            raise ValueError(f"{where}: override {entry!r} is not of the form section.key=value")
        try:
            parsed = yaml.safe_load(value)
            stage_config({name: {field: parsed}}, name)
        except (ConfigError, yaml.YAMLError) as err:
            raise ValueError(f"{where}: override {entry!r}: {err}") from None
        result.setdefault(name, {})[field] = parsed
    return result


def object_section(config: dict, sheet: pd.DataFrame, obj: str, name: str, overlay: dict | None = None) -> dict:
    """Config section ``name`` (a plain dict): ``config``'s, then an ``overlay``'s (a result tree's, e.g. the
    oracle profile), then object ``obj``'s overrides from the sheet."""
    overrides = parse_overrides(sheet.loc[obj, "overrides"], f"object {obj!r}")
    return {**config.get(name, {}), **(overlay or {}).get(name, {}), **overrides.get(name, {})}
