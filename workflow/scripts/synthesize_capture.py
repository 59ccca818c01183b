"""Snakemake adapter for rule synthesize_capture."""
from pathlib import Path

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from hhor.capture.synthesize import synthesize_capture
from hhor.config import HandConfig, SynthesizeConfig, section

synthesize_capture(
    snakemake.params.source,
    Path(snakemake.output.video).parent,
    section(SynthesizeConfig, snakemake.params.synthesize, "synthesize"),
    section(HandConfig, snakemake.params.hand, "hand"),
)
