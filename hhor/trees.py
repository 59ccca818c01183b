"""Result trees: where the workflow writes the method's results and where the labelled oracle diagnostic's.

``results/`` is the method as a user runs it on a video: tracked cameras, estimated semantic maps, no ground truth
anywhere in the reconstruction. ``results/oracle/`` (:data:`ORACLE_TREE`) is the same chain with the overlay of
``config/profiles/oracle.yaml`` applied on top of the config: NeuS on a synthetic capture's ground-truth cameras and
maps, which isolates the reconstruction from the tracking error. Only that tree may name a ground-truth input
(:data:`GROUNDTRUTH_INPUTS`); scoring rules read ground truth in either tree. The frames and the hand tracking are
shared: an overlay changes only the sections :data:`TREE_SECTIONS`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import yaml

from hhor.config import ConfigError, stage_config

METHOD_TREE = "results"
ORACLE_TREE = "results/oracle"
# Settings (section -> key -> value) that feed ground truth into the reconstruction.
GROUNDTRUTH_INPUTS = {
    "neus": {"cameras": "groundtruth", "semantics": "groundtruth"},
    "masks": {"source": "groundtruth"},
    "keypoints": {"detector": "groundtruth"},
}
# Sections an overlay may change. The captures, their frames and the hand tracking (results/<id>/frames, hand/) are
# shared by the trees; the maps, NeuS, the object meshes and the scores are each tree's own.
TREE_SECTIONS = ("masks", "neus", "post", "evaluate")


def oracle_overlay(path: str | Path) -> dict[str, dict]:
    """The config overlay of the oracle tree, read from ``path`` (YAML: sections of stages after the capture);
    every key is checked against the typed config; a missing file or a bad section raises naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"oracle profile {path} does not exist")
    overlay = yaml.safe_load(path.read_text()) or {}
    for name, values in overlay.items():
        if name not in TREE_SECTIONS:
            raise ConfigError(f"{path}: section {name!r} cannot differ between result trees "
                              f"(allowed: {', '.join(TREE_SECTIONS)})")
        stage_config({name: values}, name)
    return overlay


def groundtruth_inputs(name: str, values: Mapping) -> list[str]:
    """The settings of config section ``name`` (its ``values``) that feed ground truth into the reconstruction,
    as ``section.key: value`` strings."""
    return [f"{name}.{key}: {gt}" for key, gt in GROUNDTRUTH_INPUTS.get(name, {}).items() if values.get(key) == gt]


def refuse_groundtruth_inputs(name: str, values: Mapping, where: str, oracle_profile: str | Path) -> None:
    """Raise ConfigError when section ``name`` of the method's tree asks for a ground-truth input."""
    bad = groundtruth_inputs(name, values)
    if bad:
        raise ConfigError(f"{where}: {', '.join(bad)} feeds ground truth into the reconstruction, which results/ never "
                          f"does; ground-truth inputs are the labelled diagnostic results/oracle/ (settings in "
                          f"{oracle_profile}): ask for results/oracle/<target> instead")
