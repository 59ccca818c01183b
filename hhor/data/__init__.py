"""Data files shipped inside the package, so that a fresh clone (or an installed wheel) renders real objects held by
a real hand without the ``../shared`` folder.

* ``hands/webxr-generic-hand/{left,right}.glb`` -- the rigged WebXR "generic hand" (MIT, (c) 2019 Amazon,
  ``LICENSE.md`` beside the files); rendered by ``synthesize.hand_mesh: webxr`` (the default) when
  ``synthesize.webxr_hand_dir`` is null (see :mod:`hhor.capture.webxr_hand`).
* ``objects/<name>/model.glb`` + ``meta.json`` -- 14 real scans in metres: 9 textured YCB objects (CC BY 4.0,
  B. Calli et al., *The YCB Object and Model Set*, 2015) and 5 white sculptures (Three D Scans, published
  without copyright restrictions); attribution in ``objects/LICENSE.md``. An objects-sheet source
  ``scan:<name>`` refers to one of them (e.g. ``scan:ycb_017_orange``), from any working directory.

The paths are taken relative to this file, which works for an editable install (the checkout) and a regular one
(site-packages) alike; ``pyproject.toml`` lists ``data/**`` as package data.
"""

from __future__ import annotations

from pathlib import Path

DATA_DIR = Path(__file__).resolve().parent
WEBXR_HAND_DIR = DATA_DIR / "hands" / "webxr-generic-hand"
SCANS_DIR = DATA_DIR / "objects"
SCAN_PREFIX = "scan:"

__all__ = ["DATA_DIR", "SCANS_DIR", "SCAN_PREFIX", "WEBXR_HAND_DIR", "scan_names", "scan_path"]


def scan_names() -> list[str]:
    """Names of the packaged scans (the folders of ``objects/`` holding a ``model.glb``), sorted."""
    return sorted(p.parent.name for p in SCANS_DIR.glob("*/model.glb"))


def scan_path(source: str) -> Path:
    """``model.glb`` of the packaged scan named by ``scan:<name>`` (or by ``<name>`` alone).

    Raises ValueError naming the source and the known scans when there is no such scan.
    """
    name = source[len(SCAN_PREFIX):] if source.startswith(SCAN_PREFIX) else source
    path = SCANS_DIR / name / "model.glb"
    if not name or "/" in name or "\\" in name or name in (".", "..") or not path.is_file():
        raise ValueError(f"{source}: no packaged scan {name!r} (in {SCANS_DIR}); known: {', '.join(scan_names())}")
    return path
