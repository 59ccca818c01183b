# The three real phone clips of ../shared/real/clips, end to end: one row per clip in results/captures.csv
# (detection, tracking, background, camera motion, held-out PSNR):
#   snakemake --cores 2 results/captures.csv --configfile config/profiles/real.yaml
# Rows whose clip is not there (no ../shared) are left out with a warning naming them.
dataset:
  objects: config/objects_real.tsv
  only: []
  skip_missing: true
frames:
  fps: 10.0   # the clips are 10 fps: every frame
