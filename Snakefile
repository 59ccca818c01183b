# hhor: reconstruct hand-held objects from monocular video (HHOR, SIGGRAPH Asia 2022), as a batch pipeline.
# Stages live in workflow/rules/*.smk; configuration in config/config.yaml (validated by workflow/schemas).
from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/capture.smk"
include: "workflow/rules/frames.smk"
include: "workflow/rules/hand.smk"
include: "workflow/rules/masks.smk"
include: "workflow/rules/neus.smk"
include: "workflow/rules/post.smk"
include: "workflow/rules/evaluate.smk"


rule all:
    input:
        "results/table1.csv",
