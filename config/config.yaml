# hhor pipeline configuration: every knob, one section per stage.
# Budget profiles (config/profiles/{quick,default,paper}.yaml) override parts of this file:
#   snakemake --cores 2 --configfile config/profiles/quick.yaml ...
# Unknown keys are rejected (workflow/schemas/config.schema.yaml).

dataset:
  # One row per object: id, name, subset (daily|sculpture), has_gt, source. `source` is
  # `procedural:<recipe>` or a mesh file (a synthetic capture is rendered from it into synthetic_root),
  # or a directory holding a real capture (video.mp4|video.MOV, bg.jpg|bg.png, optional gt_mesh.*).
  # Switch to config/objects_scans.tsv to render the real scans in ../shared/objects instead.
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
  slip_mm: 2.0        # hand-object slip amplitude (translation)
  slip_deg: 2.0       # hand-object slip amplitude (rotation)
  hand_mesh: own      # own: render the hand model; webxr: render the shared rigged hand (../shared/hands)
  webxr_hand_dir: ../shared/hands/webxr-generic-hand
  object_size: null   # rescale mesh-file objects so their longest extent is this many metres
  hand_distance_m: 0.45
  noise_sigma: 0.012
  seed: 0

frames:
  fps: 6.0            # paper: every 5th frame of a 30 fps video
  scale: 1.0          # resize factor for frames and background
