"""Snakemake adapter for rule evaluate."""
import sys

sys.stderr = open(snakemake.log[0], "w")
sys.excepthook = lambda kind, error, tb: (sys.__excepthook__(kind, error, tb),  # the traceback to the log,
                                          print(f"{kind.__name__}: {error}", file=sys.__stderr__))  # its last line to the console

from hhor.config import EvalConfig, section
from hhor.eval.evaluate import evaluate_object

evaluate_object(snakemake.input.mesh, snakemake.input.get("gt_mesh"), snakemake.input.neus_metrics, snakemake.output.metrics,
                snakemake.output.preview, section(EvalConfig, snakemake.params.evaluate, "evaluate"), canonical=snakemake.params.canonical)
