$schema: "https://json-schema.org/draft/2020-12/schema"
description: hhor pipeline configuration (config/config.yaml)
type: object
additionalProperties: false
required: [dataset, hand, synthesize, frames]
properties:
  dataset:
    type: object
    additionalProperties: false
    required: [objects, synthetic_root]
    properties:
      objects: {type: string, description: "objects sheet (TSV)"}
      synthetic_root: {type: string}
      only: {type: array, items: {type: string}, default: []}
      skip_missing: {type: boolean, default: false, description: "leave out rows whose mesh, video or capture is not there"}
  hand:
    type: object
    additionalProperties: false
    properties:
      side: {enum: [auto, right, left]}
      model_path: {type: ["string", "null"]}
  synthesize:
    type: object
    additionalProperties: false
    properties:
      width: {type: integer, minimum: 64}
      height: {type: integer, minimum: 64}
      fps: {type: number, exclusiveMinimum: 0}
      duration_s: {type: number, exclusiveMinimum: 0}
      speed: {type: number, exclusiveMinimum: 0}
      slip_mm: {type: number, minimum: 0}
      slip_deg: {type: number, minimum: 0}
      hand_mesh: {enum: [own, webxr], default: webxr}
      webxr_hand_dir: {type: ["string", "null"], default: null, description: "null: the hand packaged in hhor/data"}
      object_size: {type: ["number", "null"], exclusiveMinimum: 0}
      hand_distance_m: {type: number, exclusiveMinimum: 0.1}
      noise_sigma: {type: number, minimum: 0}
      seed: {type: integer}
  frames:
    type: object
    additionalProperties: false
    properties:
      fps: {type: number, exclusiveMinimum: 0}
      scale: {type: number, exclusiveMinimum: 0, maximum: 1}
      max_side: {type: integer, minimum: 0}
      max_camera_motion_px: {type: number, exclusiveMinimum: 0}
      allow_moving_camera: {type: boolean}
      min_decoded_fraction: {type: number, minimum: 0, maximum: 1}
  keypoints:
    type: object
    additionalProperties: false
    properties:
      detector: {enum: [mediapipe, groundtruth]}
      min_confidence: {type: number, minimum: 0, maximum: 1}
      retry_crop: {type: boolean}
      tracking: {type: boolean}
      border_margin_px: {type: number, minimum: 0}
      min_keypoints: {type: integer, minimum: 4, maximum: 21}
      min_detected_fraction: {type: number, minimum: 0, maximum: 1}
      noise_px: {type: number, minimum: 0}
      outlier_rate: {type: number, minimum: 0, maximum: 1}
      seed: {type: integer}
  fit:
    type: object
    additionalProperties: false
    properties:
      w_temporal: {type: number, minimum: 0}
      w_reg: {type: number, minimum: 0}
      robust_scale_px: {type: number, exclusiveMinimum: 0}
      iterations_rt: {type: integer, minimum: 0}
      iterations_all: {type: integer, minimum: 0}
      reject_factor: {type: number, minimum: 0}
      extrapolate_frames: {type: integer, minimum: 0}
      share_hand_params: {type: boolean}
      refine_features: {type: boolean}
      feature_gap: {type: integer, minimum: 1}
      feature_upsample: {type: number, exclusiveMinimum: 0}
      feature_anchor_weight: {type: number, exclusiveMinimum: 0}
      focal_px: {type: ["number", "null"], exclusiveMinimum: 0}
      focal_factor: {type: number, exclusiveMinimum: 0}
      sphere_margin: {type: number, exclusiveMinimum: 0}
  masks:
    type: object
    additionalProperties: false
    properties:
      source: {enum: [estimated, groundtruth]}
      blur_sigma: {type: number, exclusiveMinimum: 0}
      dark_offset: {type: number, minimum: 0}
      chroma_threshold: {type: number, exclusiveMinimum: 0}
      brightness_threshold: {type: number, exclusiveMinimum: 0}
      shadow_chroma: {type: number, minimum: 0}
      weak_threshold: {type: number, exclusiveMinimum: 0}
      grow_px: {type: integer, minimum: 0}
      near_hand: {type: number, minimum: 0}
      texture_ncc: {type: number, minimum: -1, maximum: 1}
      min_blob: {type: number, minimum: 0, maximum: 1}
      max_changed_fraction: {type: number, exclusiveMinimum: 0, maximum: 1}
      colour_bins: {type: integer, minimum: 2}
      brightness_bins: {type: integer, minimum: 1}
      prior_sigma_px: {type: number, exclusiveMinimum: 0}
      palm_prior: {type: number}
      colour_weight: {type: number, minimum: 0}
      forearm_object_llr: {type: number, minimum: 0}
      grabcut_iterations: {type: integer, minimum: 0}
      forearm_margin: {type: number, exclusiveMinimum: 0}
      forearm_length_m: {type: number, exclusiveMinimum: 0}
  neus:
    type: object
    additionalProperties: false
    properties:
      backend: {enum: [grid, mlp]}
      grid_resolution: {type: integer, minimum: 17}
      cameras: {enum: [groundtruth, tracked]}
      semantics: {enum: [groundtruth, masks]}
      iterations: {type: integer, minimum: 1}
      batch_rays: {type: integer, minimum: 1}
      n_samples: {type: integer, minimum: 2}
      n_importance: {type: integer, minimum: 0}
      up_sample_steps: {type: integer, minimum: 0}
      skip_weight: {type: number, minimum: 0, maximum: 1}
      eikonal_fraction: {type: number, exclusiveMinimum: 0, maximum: 1}
      lr: {type: number, exclusiveMinimum: 0}
      grid_lr: {type: number, exclusiveMinimum: 0}
      pose_lr: {type: number, minimum: 0}
      pose_decay: {type: number, minimum: 0}
      pose_start: {type: number, minimum: 0, maximum: 1}
      pose_polish: {type: integer, minimum: 0}
      pose_polish_rays: {type: integer, minimum: 1}
      coarse_to_fine: {enum: [features, gradient]}
      fix_gauge: {type: boolean}
      warmup: {type: number, minimum: 0, maximum: 1}
      cos_anneal: {type: number, minimum: 0, maximum: 1}
      variance_init: {type: number}
      forearm: {enum: [background, unknown]}
      s_end: {type: number, minimum: 0}
      s_until: {type: number, minimum: 0, maximum: 1}
      guided_weighting: {enum: [none, silhouette, all]}
      background_band: {type: number, minimum: 0, maximum: 1}
      weight_mask: {type: number, minimum: 0}
      weight_eikonal: {type: number, minimum: 0}
      weight_semantic: {type: number, minimum: 0}
      weight_deformation: {type: number, minimum: 0}
      deformation_model: {enum: [field, object_rigid]}
      deformation_anneal: {type: boolean}
      gate_resolution: {type: integer, minimum: 0}
      gate_every: {type: integer, minimum: 1}
      holdout_every: {type: integer, minimum: 0}
      train_interpolated: {type: boolean}
      checkpoint_every: {type: integer, minimum: 1}
      render_scale: {type: number, exclusiveMinimum: 0, maximum: 1}
      mesh_resolution: {type: integer, minimum: 16}
      mesh_labels: {enum: [views, head]}
      device: {enum: [auto, cpu, cuda]}
      seed: {type: integer}
  post:
    type: object
    additionalProperties: false
    properties:
      min_component_fraction: {type: number, minimum: 0, maximum: 1}
      fill_method: {enum: [fair, poisson]}
      fair_rings: {type: integer, minimum: 0}
      sample_points: {type: integer, minimum: 100}
      poisson_depth: {type: integer, minimum: 4, maximum: 12}
      poisson_scale: {type: number, minimum: 1}
      trim_distance: {type: number, minimum: 0}
      density_quantile: {type: number, minimum: 0, exclusiveMaximum: 1}
      close_holes: {type: boolean}
      seed: {type: integer}
  evaluate:
    type: object
    additionalProperties: false
    properties:
      n_points: {type: integer, minimum: 100}
      icp_starts: {enum: [1, 24]}
      icp_points: {type: integer, minimum: 10}
      icp_iterations: {type: integer, minimum: 1}
      icp_scale: {type: boolean}
      hhor_samples: {type: integer, minimum: 10}
      seed: {type: integer}
