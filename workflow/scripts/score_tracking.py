"""Snakemake adapter for rules score_tracking and score_tracking_per_frame: the fit's own figures and its scores."""
import json
import sys

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

from hhor.eval.hand import score_fit
from hhor.tables import read_json

scores = score_fit(snakemake.input.fit, snakemake.input.frames, snakemake.input.gt, snakemake.input.gt_mesh)
with open(snakemake.output[0], "w") as out:
    json.dump({**read_json(snakemake.input.metrics), **scores}, out, indent=1)
