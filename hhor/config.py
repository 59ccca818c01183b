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

    ``side`` auto (the default): rule ``detect_keypoints`` decides from MediaPipe's handedness over the sequence
    and stores it in ``keypoints.npz`` and ``fit.npz``, which later stages read; right / left overrides it.
    ``model_path`` None uses the project's own open hand model; a path to an official MANO ``.pkl``
    (``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl``) uses that instead.
    """

    side: Literal["auto", "right", "left"] = "auto"  # auto: decided by detect_keypoints from MediaPipe's handedness
    model_path: str | None = None

    @property
    def render_side(self) -> str:
        """The side a synthetic capture renders: ``side``, or right when auto."""
        return "right" if self.side == "auto" else self.side

    def resolve(self, detected: str, where: str) -> str:
        """The side a stage uses given the side ``detected`` by detect_keypoints (stored in ``where``): ``detected``
        when ``side`` is auto; ValueError naming ``where`` when ``side`` is set and disagrees."""
        if detected not in ("right", "left"):
            raise ValueError(f"{where} holds hand side {detected!r}: run detect_keypoints again")
        if self.side != "auto" and detected != self.side:
            raise ValueError(f"{where} holds a {detected} hand but hand.side is {self.side}: run detect_keypoints again (or set hand.side: auto)")
        return detected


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
    hand_mesh: Literal["own", "webxr"] = "webxr"  # webxr: the packaged rigged WebXR hand (not the tracker's model); own: the model
    webxr_hand_dir: str | None = None  # None: the packaged copy (hhor/data/hands/webxr-generic-hand); or a folder with left.glb / right.glb
    object_size: float | None = None  # rescale mesh-file objects so the longest extent is this (m)
    hand_distance_m: float = 0.45  # wrist distance from the camera
    noise_sigma: float = 0.012  # sensor noise std-dev (fraction of full scale)
    seed: int = 0


@dataclass(frozen=True)
class FramesConfig:
    """Frame extraction (rule ``extract_frames``): sampling rate, resolution and the checks of the capture.

    The frames are resized by ``scale`` and then, if their longest side still exceeds ``max_side``, down to it;
    ``frames.json`` records the factor applied (``applied_scale``). Intrinsics follow the extracted frames:
    ``fit.focal_factor`` multiplies their min(H, W), and ``fit.focal_px`` is in their pixels (a focal length
    calibrated on the original video must be multiplied by ``applied_scale``).
    """

    fps: float = 6.0
    scale: float = 1.0  # resize factor applied to frames and background (paper: 4K -> 0.5)
    max_side: int = 1280  # px; longest side of the extracted frames, larger ones are resized down (0 = off)
    max_camera_motion_px: float = 5.0  # px of the extracted frames; background motion over the clip that stops the job
    allow_moving_camera: bool = False  # warn instead of stopping when the camera moves (recorded in frames.json)
    min_decoded_fraction: float = 0.9  # stop when fewer of the header's frames decode (a truncated file)


@dataclass(frozen=True)
class KeypointsConfig:
    """2D hand keypoints (rule ``detect_keypoints``); the hand side comes from ``hand.side``.

    ``groundtruth`` (synthetic captures only) gives the true projections plus Gaussian noise of ``noise_px`` px
    per coordinate, with a fraction ``outlier_rate`` of the keypoints moved to uniformly random image points.
    """

    detector: Literal["mediapipe", "groundtruth"] = "mediapipe"
    min_confidence: float = 0.3  # MediaPipe's minimum detection confidence
    retry_crop: bool = True  # crop tracking passes: the landmark model on upscaled crops around the tracked hand
    tracking: bool = True  # MediaPipe's video (tracking) mode over the frames in order; false: each frame on its own
    border_margin_px: float = 0.0  # keypoints farther than this outside the image get confidence 0
    min_keypoints: int = 6  # a frame counts as detected with at least this many keypoints of confidence > 0
    min_detected_fraction: float = 0.5  # stop with an error if fewer frames than this have a hand
    noise_px: float = 0.0  # groundtruth detector: noise std-dev per coordinate
    outlier_rate: float = 0.0  # groundtruth detector: fraction of keypoints replaced by random image points
    seed: int = 0


@dataclass(frozen=True)
class FitConfig:
    """Whole-sequence hand fit (rule ``fit_hand``): ``E = E_2D + w_temporal E_t + w_reg E_reg``."""

    w_temporal: float = 1000.0  # paper's omega_1 is 1e-4, but our E_2D is in px² (Cauchy-scaled), where 1e-4 leaves
    # E_t negligible (|ΔR|_F² ~ 0.01 per 6° step); 1e3 chosen on bench/bench_hand_fit.py (1e2: no effect, 1e5: too stiff)
    w_reg: float = 5e-4  # paper's omega_2
    robust_scale_px: float = 8.0  # Cauchy scale of the reprojection residual
    iterations_rt: int = 30  # LBFGS iterations, stage 1 (R, T only)
    iterations_all: int = 100  # LBFGS iterations, stage 2 (everything), run twice with a PnP re-initialisation
    reject_factor: float = 1.5  # frames whose reprojection error exceeds this x the sequence median are dropped
    # (cameras interpolated) and stage 2 runs again; 0 disables. Not in the paper: MediaPipe garbles palm-facing frames
    extrapolate_frames: int = 0  # unobserved frames before the first / after the last observation continue the nearest
    # observed frames' angular velocity for up to this many frames (then hold); 0: hold the nearest camera
    share_hand_params: bool = True  # false: theta, beta per frame (paper appendix)
    refine_features: bool = True  # bundle-adjust the fitted cameras with SIFT tracks on the foreground (hhor.hand.bundle)
    feature_gap: int = 3  # match each observed frame with the next this many observed frames
    feature_upsample: float = 2.0  # upsampling of the foreground's box before feature detection
    feature_anchor_weight: float = 0.1  # weight of the hand-keypoint term that anchors the bundle adjustment
    focal_px: float | None = None  # None: f = focal_factor * min(H, W)
    focal_factor: float = 1.2
    sphere_margin: float = 1.5  # NeuS bounding sphere radius = margin * the hand's radius about its bbox centre


@dataclass(frozen=True)
class NeusConfig:
    """Dense reconstruction (rules ``train_neus``, ``extract_mesh``); budgets in config/profiles/*.yaml.

    Loss weights are the paper's; ``lr`` is for network weights, ``grid_lr`` for grid features, ``pose_lr`` for
    the per-frame se(3) corrections. ``warmup`` and ``cos_anneal`` are fractions of ``iterations``.
    """

    backend: Literal["grid", "mlp"] = "grid"
    grid_resolution: int = 128  # grid backend: vertices per axis of the finest level over the bounding cube
    cameras: Literal["tracked", "groundtruth"] = "tracked"  # groundtruth: the oracle's (hhor.trees)
    semantics: Literal["masks", "groundtruth"] = "masks"
    iterations: int = 1000
    batch_rays: int = 512
    n_samples: int = 32
    n_importance: int = 32
    up_sample_steps: int = 2
    skip_weight: float = 1.0e-4
    eikonal_fraction: float = 0.25
    lr: float = 1.0e-3
    grid_lr: float = 1.0e-2
    pose_lr: float = 3.0e-4  # 1e-3 refined exact or tracked cameras into a worse object (docs/results/neus.md)
    pose_decay: float = 3.0  # decoupled decay of the se(3) corrections towards 0 (AdamW; bounds Adam's random walk)
    pose_start: float = 0.0  # fraction of iterations before which the corrections stay 0 (lr 0; Adam's moments still accumulate)
    pose_polish: int = 4  # Levenberg–Marquardt rounds on the pose corrections alone against the frozen scene, after the iterations
    pose_polish_rays: int = 512  # pixels per frame and polish round, drawn by image gradient (hhor.neus.pose_polish)
    coarse_to_fine: Literal["features", "gradient"] = "features"  # what the BARF weights act on (hhor.neus.encodings)
    fix_gauge: bool = True  # after every step remove the corrections' common world motion and the object's mean motion (hhor.neus.poses)
    warmup: float = 0.05
    cos_anneal: float = 0.1
    variance_init: float = 0.3  # initial s = exp(10·v) (NeuS: 0.3, s = 20)
    forearm: Literal["background", "unknown"] = "unknown"  # the maps' forearm pixels: never drawn, or background
    s_end: float = 600.0  # scheduled floor of s rises geometrically from exp(10·variance_init) to this; 0: off
    s_until: float = 0.5  # fraction of iterations at which the floor reaches s_end
    guided_weighting: Literal["none", "silhouette", "all"] = "silhouette"  # guided sampling: which losses get π/q ray weights
    background_band: float = 0.04  # guided sampling: background rays within this fraction of min(H, W) of the silhouette; 0: anywhere
    weight_mask: float = 5.0
    weight_eikonal: float = 0.1
    weight_semantic: float = 0.1
    weight_deformation: float = 10.0
    deformation_model: Literal["field", "object_rigid"] = "object_rigid"  # object_rigid: one gated rigid motion per frame; field: the paper's SE(3) field
    deformation_anneal: bool = True  # coarse-to-fine frequencies of the deformation field's encoding (Nerfies)
    gate_resolution: int = 64  # object_rigid: lattice vertices per axis the gate (object probability) is tabulated on; 0: exact
    gate_every: int = 50  # object_rigid: iterations between tabulations of the gate
    holdout_every: int = 10
    train_interpolated: bool = False  # tracked cameras: keep the frames whose camera was interpolated (see hhor.neus.data)
    checkpoint_every: int = 500
    render_scale: float = 0.125
    mesh_resolution: int = 192
    mesh_labels: Literal["views", "head"] = "views"  # vertex labels: votes of the semantic maps, or the semantic head
    device: Literal["auto", "cpu", "cuda"] = "auto"
    seed: int = 0


@dataclass(frozen=True)
class MasksConfig:
    """Semantic maps (rule ``make_masks``): foreground from the background photo, hand/object split, forearm cut.

    ``groundtruth`` (synthetic captures only) copies the rendered labels (forearm -> background). Colour
    differences are log-ratios of the blurred frame and background (+``dark_offset``, 0-255 scale); see
    :mod:`hhor.masks.foreground` for how the thresholds combine.
    """

    source: Literal["estimated", "groundtruth"] = "estimated"
    blur_sigma: float = 1.0  # Gaussian blur (px) of frame and background before differencing
    dark_offset: float = 10.0  # added to 0-255 values before the log-ratio (damps noise in dark regions)
    chroma_threshold: float = 0.10  # log-ratio chroma change that is foreground anywhere
    brightness_threshold: float = 0.10  # brightening (or darkening with a colour change) that is foreground
    shadow_chroma: float = 0.15  # darkening with less chroma change than this may be a shadow
    weak_threshold: float = 0.06  # any change above this is foreground next to confident foreground ...
    grow_px: int = 80  # ... within this many pixels of it ...
    near_hand: float = 0.4  # ... and within this fraction of the hand's image size of the hand prior
    texture_ncc: float = 0.85  # a textured patch that correlates this well with the background is background (0.6 took object parts: docs/results/masks.md)
    min_blob: float = 0.001  # connected components smaller than this fraction of the image are dropped
    max_changed_fraction: float = 0.6  # more changed pixels than this in most frames: background does not match
    colour_bins: int = 48  # chromaticity bins per axis of the per-video hand/object colour models ...
    brightness_bins: int = 4  # ... times this many brightness bins (hhor.masks.colour)
    prior_sigma_px: float = 3.0  # softness of the rendered-hand prior at its boundary
    palm_prior: float = 0.5  # cap of the prior where the rendered hand shows its palm side (the object may cover it)
    colour_weight: float = 1.0  # weight of the colour log-likelihood ratio against the prior
    forearm_object_llr: float = 2.0  # forearm-region foreground with colour llr below minus this stays object
    grabcut_iterations: int = 2  # GrabCut refinement of the hand/object split (0: off)
    forearm_margin: float = 1.5  # forearm proxy radius / wrist radius (wide enough to catch a forearm the tracked wrist misses)
    forearm_length_m: float = 0.35


@dataclass(frozen=True)
class PostConfig:
    """Mesh post-processing (rules ``split_mesh``, ``fill_mesh``); see :mod:`hhor.post`.

    Distances are fractions of the split object mesh's bounding-box diagonal.
    """

    min_component_fraction: float = 0.1  # keep components with at least this fraction of the largest's area
    fill_method: str = "fair"  # fair: close each hole and fair the patch (thin plate); poisson: screened Poisson
    fair_rings: int = 2  # fair: rings of input vertices around each patch that are faired with it
    sample_points: int = 100_000  # oriented surface samples fed to Poisson
    poisson_depth: int = 8  # octree depth of the screened Poisson reconstruction
    poisson_scale: float = 1.5  # Poisson cube / samples' bbox (1.1 clips fills that bulge past the samples' bbox)
    trim_distance: float = 0.15  # drop Poisson vertices farther than this from every sample (0: off)
    density_quantile: float = 0.0  # drop Poisson vertices below this density quantile (0: off; cuts hole fills)
    close_holes: bool = True  # close the holes trimming leaves (pymeshlab) so the result stays watertight
    seed: int = 0


@dataclass(frozen=True)
class EvalConfig:
    """Geometry metrics (rule ``evaluate``); see :mod:`hhor.eval.geometry` for the definitions."""

    n_points: int = 30_000  # area-uniform surface samples per mesh for Chamfer and F-score
    icp_starts: int = 24  # initial rotations of the multi-start ICP: 24 (rotation group of the cube) or 1 (identity)
    icp_points: int = 5000  # samples per mesh used inside ICP
    icp_iterations: int = 50
    icp_scale: bool = False  # also fit a scale (similarity ICP); the output says which was used
    hhor_samples: int = 500  # surface samples of trimesh mesh_other's ICP in cd_hhor (its default)
    seed: int = 0


_SECTIONS: dict[str, type] = {
    "hand": HandConfig, "synthesize": SynthesizeConfig, "frames": FramesConfig, "keypoints": KeypointsConfig, "fit": FitConfig,
    "neus": NeusConfig, "masks": MasksConfig, "post": PostConfig, "evaluate": EvalConfig,
}  # fmt: skip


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
