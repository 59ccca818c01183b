# hhor pipeline configuration: every knob, one section per stage, one comment line per key (meaning, unit, values).
# Budget profiles (config/profiles/{quick,default,long,paper}.yaml) override parts of this file:
#   snakemake --cores 2 results/table1.csv --configfile config/profiles/quick.yaml
# The oracle tree results/oracle/ applies config/profiles/oracle.yaml itself: never pass it with --configfile.
# Unknown keys are rejected (workflow/schemas/config.schema.yaml). Why each value is what it is: docs/config.md.

dataset:
  # One row per object: id, name, subset (daily|sculpture), has_gt, source. `source` is `scan:<name>`
  # (a real scan shipped in the package, hhor/data/objects/<name>, found from any working directory),
  # `procedural:<recipe>` or a mesh file (a synthetic capture is rendered from any of these into
  # synthetic_root), or a directory holding a real capture (video.mp4|video.MOV, bg.jpg|bg.png, optional
  # gt_mesh.*). The default sheet's 14 objects with GT are packaged scans (9 YCB, 5 sculptures).
  # Switch to config/objects_scans.tsv to render its 19 real scans, read from ../shared/objects, instead.
  objects: config/objects.tsv
  synthetic_root: data/synthetic
  only: []            # run only these object ids (empty: all rows)
  skip_missing: false # true: leave out the rows whose mesh, video or capture directory is not there (with a warning)

hand:
  side: auto          # which hand holds the object: auto (MediaPipe's handedness over the video), right, left
  model_path: null    # null: the project's open hand model; or a path to an official MANO_RIGHT.pkl / MANO_LEFT.pkl

synthesize:
  width: 640
  height: 480
  fps: 30.0
  duration_s: 10.0
  speed: 1.0          # turning speed: 0.5 slow, 1 normal, 2 fast (paper appendix)
  slip_mm: 2.0        # hand-object slip amplitude (translation; zero mean over the clip, so gt_mesh.ply is the mean pose)
  slip_deg: 2.0       # hand-object slip amplitude (rotation)
  hand_mesh: webxr    # webxr: render the rigged WebXR hand, which the tracker does not know; own: render the tracker's hand model
  webxr_hand_dir: null  # null: the hand packaged in hhor/data/hands/webxr-generic-hand; or a folder holding left.glb and right.glb
  object_size: null   # rescale mesh-file objects so their longest extent is this many metres
  hand_distance_m: 0.45
  noise_sigma: 0.012
  seed: 0

frames:
  fps: 6.0            # paper: every 5th frame of a 30 fps video
  scale: 1.0          # resize factor for frames and background
  max_side: 1280      # px, longest side of the frames after scale; larger is resized down (0 = off); fit.focal_px is in these px
  max_camera_motion_px: 5.0  # px of the frames, background motion over the clip beyond which the job stops (still camera)
  allow_moving_camera: false  # true: warn and go on when the camera moves (frames.json camera_motion_px, moving_camera)
  min_decoded_fraction: 0.9   # 0-1, stop when fewer of the header's frames decode (truncated file); any loss warns

keypoints:
  detector: mediapipe       # mediapipe; groundtruth (true projections + noise) is for benchmarks, never the workflow
  min_confidence: 0.3       # MediaPipe minimum detection confidence
  retry_crop: true          # crop tracking: the landmark model on upscaled crops around the tracked hand
  tracking: true            # MediaPipe's video (tracking) mode over the frames in order; false: each frame on its own
  border_margin_px: 0.0     # keypoints farther than this (px) outside the image get confidence 0
  min_keypoints: 6          # a frame counts as detected with at least this many keypoints of confidence > 0
  min_detected_fraction: 0.5  # stop with an error when fewer frames than this have a hand
  noise_px: 0.0             # groundtruth detector: Gaussian noise std-dev per coordinate (px)
  outlier_rate: 0.0         # groundtruth detector: fraction of keypoints moved to random image points
  seed: 0

fit:
  w_temporal: 1000.0        # E_t weight; paper omega_1 = 1e-4, negligible against our px^2 E_2D (see FitConfig)
  w_reg: 0.0005             # E_reg weight (paper omega_2)
  robust_scale_px: 8.0      # Cauchy scale of the reprojection residual
  iterations_rt: 30         # LBFGS iterations of stage 1 (R, T only)
  iterations_all: 100       # LBFGS iterations of stage 2 (everything), run twice around a PnP re-initialisation
  reject_factor: 1.5        # drop frames with reprojection error > 1.5 x the sequence median, refit (0: off; not in the paper)
  extrapolate_frames: 0     # unobserved end frames continue the observed angular velocity for up to this many frames (0: hold)
  share_hand_params: true   # false: pose and shape per frame (paper appendix)
  refine_features: true     # bundle-adjust the fitted cameras with SIFT tracks on the foreground (not in the paper)
  feature_gap: 3            # match each observed frame with the next 3 observed frames
  feature_upsample: 2.0     # upsample the foreground's box 2x before detecting features (the object is small)
  feature_anchor_weight: 0.1   # weight of the hand keypoints that anchor the bundle adjustment (gauge and scale)
  focal_px: null            # null: f = focal_factor * min(H, W), principal point at the centre
  focal_factor: 1.2
  sphere_margin: 1.5        # NeuS bounding sphere = 1.5 x the fitted hand's radius about its bbox centre

masks:
  source: estimated         # estimated: from frames, background and hand fit; groundtruth: rendered labels (results/oracle/ only)
  blur_sigma: 1.0           # px, blur of frame and background before differencing
  dark_offset: 10.0         # added to 0-255 values before the log-ratio (damps noise in dark regions)
  chroma_threshold: 0.10    # log-ratio chroma change that is foreground anywhere
  brightness_threshold: 0.10  # brightening, or darkening with a colour change, that is foreground anywhere
  shadow_chroma: 0.15       # darkening with less chroma change than this may be a cast shadow
  weak_threshold: 0.06      # weaker changes are foreground only when grown from confident foreground ...
  grow_px: 80               # ... by at most this many pixels ...
  near_hand: 0.4            # ... within this fraction of the hand's image size of the rendered hand
  texture_ncc: 0.85         # textured patches that correlate this well with the background are background
  min_blob: 0.001           # drop components smaller than this fraction of the image
  max_changed_fraction: 0.6 # error if most frames differ from the background photo in more pixels than this
  colour_bins: 48           # chromaticity bins per axis of the per-video hand/object colour models ...
  brightness_bins: 4        # ... times this many brightness bins (shading moves a colour along brightness only)
  prior_sigma_px: 3.0       # softness (px) of the rendered-hand prior at its boundary
  palm_prior: 0.5           # cap of the prior where the rendered hand shows its palm side (the object may cover it)
  colour_weight: 1.0        # weight of the colour log-likelihood ratio against the prior
  forearm_object_llr: 2.0   # forearm-region foreground with a colour llr below minus this stays object (held in front)
  grabcut_iterations: 2     # GrabCut refinement of the hand/object split (0: off)
  forearm_margin: 1.5       # forearm proxy radius / wrist radius
  forearm_length_m: 0.35

neus:
  backend: grid         # grid: multi-resolution feature grid (fast); mlp: the paper's 8x256 SDF network
  grid_resolution: 128  # grid: vertices per axis of the finest of its 8 levels over the bounding cube (16 at the coarsest)
  cameras: tracked       # tracked (results/<id>/hand/cameras*.npz); groundtruth only in results/oracle/ (config/profiles/oracle.yaml)
  semantics: masks       # masks (<tree>/<id>/masks PNGs 0-3); groundtruth (gt/semantic.npz) only in results/oracle/
  iterations: 2000      # joint training iterations (quick profile 300, long 4000, paper 100000)
  batch_rays: 512
  n_samples: 32         # stratified samples per ray (paper 64)
  n_importance: 32      # NeuS up-sampled samples per ray (paper 64)
  up_sample_steps: 2    # paper 4
  skip_weight: 1.0e-4   # samples whose weight (estimated from the up-sampling SDF) is <= this are not rendered; 0: off
  eikonal_fraction: 0.25  # random fraction of samples the eikonal term is evaluated on (unbiased); 1: all
  lr: 1.0e-3            # network weights (paper 5e-4)
  grid_lr: 1.0e-2       # grid features
  pose_lr: 3.0e-4       # learning rate of the per-frame se(3) pose corrections
  pose_decay: 3.0       # decoupled (AdamW) decay of the se(3) pose corrections towards 0
  pose_start: 0.0       # fraction of iterations before which the pose corrections stay 0
  pose_polish: 4        # Levenberg–Marquardt rounds on the pose corrections alone after the iterations (hhor.neus.pose_polish); 0: off
  pose_polish_rays: 512  # pixels per frame and polish round, drawn near the silhouette in proportion to the image gradient
  coarse_to_fine: features  # what the BARF weights act on: features (the field's finer levels) or gradient (the pose/motion gradient only)
  fix_gauge: true       # after every step, project out the pose corrections' common world motion and the object's mean motion
  warmup: 0.05          # fraction of iterations (paper 5k of 100k)
  cos_anneal: 0.1       # fraction of iterations for NeuS's cos annealing
  variance_init: 0.3    # initial sharpness s = exp(10 v) = 20 (NeuS)
  forearm: unknown      # the maps' forearm pixels (label 3): unknown (never drawn) or background (the mask loss says empty)
  s_end: 600.0          # floor of the sharpness s, rising geometrically from exp(10 variance_init) to this (0: s purely learned)
  s_until: 0.5          # fraction of iterations at which the floor reaches s_end
  guided_weighting: silhouette  # guided sampling: weight rays by uniform/guided class share in the mask+semantic losses (none: plain means, all: colour too)
  background_band: 0.04  # guided sampling draws background rays within this fraction of min(H, W) of the silhouette (0: anywhere)
  weight_mask: 5.0
  weight_eikonal: 0.1
  weight_semantic: 0.1
  weight_deformation: 10.0
  deformation_model: object_rigid  # object_rigid (one gated rigid motion of the object per frame) or field (the paper's SE(3) field)
  deformation_anneal: true  # deformation field encoding goes coarse-to-fine over the first half (Nerfies windowed encoding)
  gate_resolution: 64   # object_rigid: the gate (head's object probability) read from a lattice of this many vertices per axis; 0: the head itself
  gate_every: 50
  holdout_every: 10     # frames i % 10 == 5 are never trained on
  train_interpolated: false  # tracked cameras: also train on (and score) frames whose camera was interpolated (no hand found)
  checkpoint_every: 500  # iterations between saves of resume.pt, from which a stopped training goes on
  render_scale: 0.125   # held-out render resolution (fraction of the frame size)
  mesh_resolution: 192
  mesh_labels: views    # vertex labels: majority of the training semantic maps that see the vertex (head: the semantic head)
  device: auto          # auto: CUDA if available, else CPU
  seed: 0

post:
  min_component_fraction: 0.1  # split: keep components with >= this fraction of the largest's area (drops floaters)
  fill_method: fair         # fill: fair (close each hole, refine the patch, fair it to a thin-plate surface) or poisson
  fair_rings: 2             # fill (fair): rings of input vertices around each patch faired with it (the ragged hand/object border)
  sample_points: 100000     # fill (poisson): oriented surface samples (outward face normals) fed to screened Poisson
  poisson_depth: 8          # fill (poisson): Poisson octree depth
  poisson_scale: 1.5        # fill (poisson): Poisson cube / samples' bbox (1.1 clips fills that bulge past the bbox)
  trim_distance: 0.15       # fill (poisson): drop Poisson vertices farther than this x bbox diagonal from every sample (0: off)
  density_quantile: 0.0     # fill (poisson): drop Poisson vertices below this density quantile (0: off; it cuts the hole fills)
  close_holes: true         # fill (poisson): close the holes trimming leaves (pymeshlab) so the mesh stays watertight
  seed: 0

evaluate:
  n_points: 30000           # area-uniform surface samples per mesh (Chamfer, F-score at 1 % and 2 %)
  icp_starts: 24            # multi-start ICP: 24 (rotation group of the cube) or 1 (identity)
  icp_points: 5000          # samples per mesh used inside ICP
  icp_iterations: 50
  icp_scale: false          # true: similarity ICP (also fits a scale); stated in the output
  hhor_samples: 500         # cd_hhor: surface samples of trimesh mesh_other's ICP (its default)
  seed: 0
