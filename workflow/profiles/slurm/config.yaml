# SLURM cluster: pip install snakemake-executor-plugin-slurm, then
#   snakemake --profile workflow/profiles/slurm results/table1.csv
executor: slurm
jobs: 50
latency-wait: 60
rerun-incomplete: true
show-failed-logs: true
# A job that fails (one that SLURM stopped at its runtime included) is submitted again, up to 3 times; a NeuS
# training then goes on from its resume.pt, saved every neus.checkpoint_every iterations.
retries: 3
default-resources:
  slurm_partition: "cpu"
  runtime: 120
  mem_mb: 8000
# No cpus_per_task: the plugin then asks SLURM for each rule's `threads` (1 for most rules, 2 for fit_hand).
set-resources:
  train_neus:
    slurm_partition: "gpu"
    slurm_extra: "'--gres=gpu:1'"
    runtime: 240
