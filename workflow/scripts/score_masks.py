"""Snakemake adapter for rule score_masks."""
import json

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from hhor.eval.masks import score_masks

scores = score_masks(snakemake.input.masks, snakemake.input.frames, snakemake.input.gt, snakemake.input.get("fit"))
with open(snakemake.output[0], "w") as out:
    json.dump(scores, out, indent=1)
