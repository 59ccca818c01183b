# hhor pipeline configuration: every knob, one section per stage.
# Budget profiles (config/profiles/{quick,default,paper}.yaml) override parts of this file:
#   snakemake --cores 2 --configfile config/profiles/quick.yaml ...
# Unknown keys are rejected (workflow/schemas/config.schema.yaml).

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

hand:
  side: right         # which hand holds the object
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

keypoints:
  detector: mediapipe       # mediapipe; groundtruth (true projections + noise) is for benchmarks, never the workflow
  min_confidence: 0.3       # MediaPipe minimum detection confidence
  retry_crop: true          # re-run MediaPipe on a crop around neighbouring detections where it missed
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
  forearm_margin: 1.5       # forearm proxy radius / wrist radius (1.25 missed the forearm of a tracked wrist that is off)
  forearm_length_m: 0.35

neus:
  backend: grid         # grid: multi-resolution feature grid (fast); mlp: the paper's 8x256 SDF network
  grid_resolution: 128  # grid: vertices per axis of the finest of its 8 levels over the bounding cube (16 at the coarsest);
                        # 256 was no better at this budget, with 1.25 GB checkpoints (bench/RESULTS.md)
  cameras: tracked       # tracked (results/<id>/hand/cameras*.npz); groundtruth only in results/oracle/ (config/profiles/oracle.yaml)
  semantics: masks       # masks (<tree>/<id>/masks PNGs 0-3); groundtruth (gt/semantic.npz) only in results/oracle/
  iterations: 2000      # default profile: ours trains in 6.7-7.9 min with one thread beside another training on this 2-core
                        # CPU (grid backend; bench/RESULTS.md, the gate on a lattice); 1000 took half the time at a higher canonical Chamfer (bench/RESULTS.md, "What the speed buys")
                        # config/profiles/long.yaml: 4000, a lower Chamfer again in twice the time ("the long profile")
  batch_rays: 512
  n_samples: 32         # stratified samples per ray (paper 64)
  n_importance: 32      # NeuS up-sampled samples per ray (paper 64)
  up_sample_steps: 2    # paper 4
  skip_weight: 1.0e-4   # samples whose weight (estimated from the up-sampling SDF) is <= this are not rendered; 0: off
  eikonal_fraction: 0.25  # random fraction of samples the eikonal term is evaluated on (unbiased); 1: all
  lr: 1.0e-3            # network weights (paper 5e-4)
  grid_lr: 1.0e-2       # grid features
  pose_lr: 3.0e-4       # per-frame se(3) corrections; 1e-3 gave a larger object CD on GT and on tracked cameras
                        # (bench/RESULTS.md, camera step), 3e-3 larger still
  pose_decay: 3.0       # decoupled decay of the se(3) corrections towards 0 (AdamW): bounds the random walk of
                        # the corrections on exact cameras (bench/RESULTS.md, camera step); 10 or more held back 3° corrections
  pose_start: 0.0       # fraction of iterations before which the corrections stay 0; 0.3 kept exact cameras from
                        # costing Chamfer, but left 2.22° of a 3° error instead of 1.62° (bench/RESULTS.md, camera step)
  pose_polish: 4        # pose polish: Levenberg–Marquardt rounds on the pose corrections alone against the frozen scene, after
                        # the iterations, ending with the mean of the second half's (hhor.neus.pose_polish); variants with
                        # pose refinement only. 4 took the 3° / 5 mm bench from 0.99–1.10° to 0.79–0.92° in about 75 s more
                        # a training (2 or 6 did as well); on exact cameras `ours` ends 0.33–0.50° off instead of
                        # 0.19–0.25° (the mesh is the frozen scene's either way); 0: off (bench/RESULTS.md, "Four polish rounds")
  pose_polish_rays: 512  # pixels per frame and polish round, drawn from the foreground and a band of background around the
                         # silhouette in proportion to the image gradient (1024 uniform draws did no better in twice the time)
  coarse_to_fine: features  # with pose corrections, what the BARF weights act on: features (the field's finer levels
                        # come on over the first half) or gradient (the field whole from the start; only the gradient
                        # reaching the cameras and the object's motion is coarse-to-fine; hhor.neus.encodings).
                        # gradient: ours' object part level (-0.027, SE 0.027, 3 seeds) and a fifth slower; the 3° bench
                        # 1.14° against 1.19°; on tracked cameras no further than features (bench/RESULTS.md,
                        # coarse-to-fine on the pose gradient only)
  fix_gauge: true       # after every step, project out the pose corrections' common world motion and the object's
                        # mean per-frame motion: the images cannot see either, and their drift moved the mesh out of the
                        # hand-canonical frame (bench/RESULTS.md, "The gauge of the per-frame parameters")
  warmup: 0.05          # fraction of iterations (paper 5k of 100k)
  cos_anneal: 0.1       # fraction of iterations for NeuS's cos annealing
  variance_init: 0.3    # initial sharpness s = exp(10 v) = 20 (NeuS)
  forearm: unknown      # the maps' forearm pixels (label 3): unknown, never drawn, as the forearm can hide the object;
                        # background, the mask loss says empty there (the default before 78bfb29; vanilla's object part 0.16 points higher over three seeds:
                        # bench/RESULTS.md, the forearm is not empty space)
  s_end: 600.0          # floor of s rises geometrically from exp(10 variance_init) to s_end (0: s purely learned; 300 about
                        # level, 1500 worse: bench/RESULTS.md, the sharpness floor)
  s_until: 0.5          # fraction of iterations at which the floor reaches s_end
  guided_weighting: silhouette  # guided sampling: weight rays by uniform/guided class share in the mask+semantic losses (none: plain means, all: colour too)
  background_band: 0.04  # guided sampling draws background rays within this fraction of min(H, W) of the hand+object silhouette
                         # (0: anywhere); drawn anywhere, the few late background rays missed the finger-object gaps, which filled up
  weight_mask: 5.0
  weight_eikonal: 0.1
  weight_semantic: 0.1
  weight_deformation: 10.0
  deformation_model: object_rigid  # object_rigid: one rigid motion of the object per frame, gated by the semantic head's
                         # object probability (hhor.neus.deformation); field: the paper's per-point SE(3) field.
                         # object_rigid gave the lower table1 Chamfer (14 objects, 0.0158 vs 0.0179; bench/RESULTS.md)
  deformation_anneal: true  # deformation field encoding goes coarse-to-fine over the first half (Nerfies windowed encoding)
  gate_resolution: 64   # object_rigid: the gate (the semantic head's object probability) is read from a lattice of 64^3
                        # vertices over the bounding cube, re-tabulated every gate_every iterations; 0: the head at every
                        # point of every warp (slower)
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
  fill_method: fair         # fill: fair (close each hole, refine the patch, fair it to a thin-plate surface) or
                            # poisson (screened Poisson of the whole object; its fills bulged: bench/RESULTS.md)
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
