# Render the real scans of ../shared/objects (instead of the procedural objects) as the synthetic dataset.
dataset:
  objects: config/objects_scans.tsv
  synthetic_root: data/scans
