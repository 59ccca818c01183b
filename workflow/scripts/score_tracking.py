"""Snakemake adapter for rules score_tracking and score_tracking_per_frame: the fit's own figures and its scores."""
import json

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from hhor.eval.hand import score_fit
from hhor.tables import read_json

scores = score_fit(snakemake.input.fit, snakemake.input.frames, snakemake.input.gt, snakemake.input.gt_mesh)
with open(snakemake.output[0], "w") as out:
    json.dump({**read_json(snakemake.input.metrics), **scores}, out, indent=1)
