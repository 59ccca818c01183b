"""Snakemake adapter for rule score_masks."""
import json
import sys

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

from hhor.eval.masks import score_masks

scores = score_masks(snakemake.input.masks, snakemake.input.frames, snakemake.input.gt, snakemake.input.get("fit"))
with open(snakemake.output[0], "w") as out:
    json.dump(scores, out, indent=1)
