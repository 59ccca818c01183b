"""Typed configuration: one frozen dataclass per pipeline stage, built from its section of ``config.yaml``.

Every stage of the library takes one of these objects, so the same checks apply whether a stage is run by
Snakemake, from the ``hhor`` command line or from Python. Unknown keys and values of the wrong type raise a
:class:`ConfigError` that names the offending key, e.g. ``config key 'frames.fsp' is unknown``.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Mapping

import yaml


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message names the key."""


@dataclass(frozen=True)
class HandConfig:
    """Hand model used by every stage.

    ``model_path`` None uses the project's own open hand model; a path to an official MANO ``.pkl``
    (``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``) uses that instead.
    """

    side: Literal["right", "left"] = "right"
    model_path: str | None = None


@dataclass(frozen=True)
class SynthesizeConfig:
    """Synthetic capture generator (rule ``synthesize_capture``)."""

    width: int = 640
    height: int = 480
    fps: float = 30.0
    duration_s: float = 10.0
    speed: float = 1.0  # 0.5 slow, 1 normal, 2 fast (paper appendix)
    slip_mm: float = 2.0  # amplitude of the hand-object slip, translation
    slip_deg: float = 2.0  # amplitude of the hand-object slip, rotation
    hand_mesh: Literal["own", "webxr"] = "own"  # webxr: render the shared rigged hand instead of the model
    webxr_hand_dir: str = "../shared/hands/webxr-generic-hand"
    object_size: float | None = None  # rescale mesh-file objects so the longest extent is this (m)
    hand_distance_m: float = 0.45  # wrist distance from the camera
    noise_sigma: float = 0.012  # sensor noise std-dev (fraction of full scale)
    seed: int = 0


@dataclass(frozen=True)
class FramesConfig:
    """Frame extraction (rule ``extract_frames``): sampling rate and resolution."""

    fps: float = 6.0
    scale: float = 1.0  # resize factor applied to frames and background (paper: 4K -> 0.5)


_SECTIONS: dict[str, type] = {"hand": HandConfig, "synthesize": SynthesizeConfig, "frames": FramesConfig}


def _check_type(key: str, value: Any, annotation: Any) -> Any:
    """Return ``value`` coerced to ``annotation`` or raise ConfigError naming ``key``."""
    origin = typing.get_origin(annotation)
    if origin is Literal:
        if value not in typing.get_args(annotation):
            raise ConfigError(f"config key '{key}' must be one of {list(typing.get_args(annotation))}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(annotation)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _check_type(key, value, arg)
            except ConfigError:
                pass
        raise ConfigError(f"config key '{key}' has invalid value {value!r} (expected {annotation})")
    if annotation is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if annotation is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if annotation is str and isinstance(value, str):
        return value
    if annotation is bool and isinstance(value, bool):
        return value
    raise ConfigError(f"config key '{key}' must be {getattr(annotation, '__name__', annotation)}, got {value!r}")


def section(cls: type, values: Mapping[str, Any] | None, name: str):
    """Build the dataclass ``cls`` from one config section, rejecting unknown keys and bad types."""
    values = dict(values or {})
    hints = typing.get_type_hints(cls)
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ConfigError(f"config key '{name}.{unknown[0]}' is unknown; known keys of '{name}': {', '.join(known)}")
    return cls(**{k: _check_type(f"{name}.{k}", v, hints[k]) for k, v in values.items()})


def stage_config(config: Mapping[str, Any], name: str):
    """Typed config of stage ``name`` (a top-level section of the config mapping)."""
    if name not in _SECTIONS:
        raise ConfigError(f"no config section '{name}'; known: {', '.join(_SECTIONS)}")
    return section(_SECTIONS[name], config.get(name), name)


def load_config(path: str | Path) -> dict[str, Any]:
    """Read a YAML config file into a dict; a missing or malformed file raises ConfigError naming it."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ConfigError(f"config file {path} is not valid YAML: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping of sections, got {type(data).__name__}")
    return data
