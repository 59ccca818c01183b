"""Snakemake adapter for rule evaluate."""

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from hhor.config import EvalConfig, section
from hhor.eval.evaluate import evaluate_object

evaluate_object(snakemake.input.mesh, snakemake.input.get("gt_mesh"), snakemake.input.neus_metrics, snakemake.output.metrics,
                snakemake.output.preview, section(EvalConfig, snakemake.params.evaluate, "evaluate"), canonical=snakemake.params.canonical)
