# SLURM cluster: pip install snakemake-executor-plugin-slurm, then
#   snakemake --profile workflow/profiles/slurm results/table1.csv
executor: slurm
jobs: 50
latency-wait: 60
rerun-incomplete: true
show-failed-logs: true
default-resources:
  slurm_partition: "cpu"
  runtime: 120
  mem_mb: 8000
  cpus_per_task: 2
set-resources:
  train_neus:
    slurm_partition: "gpu"
    slurm_extra: "'--gres=gpu:1'"
    runtime: 240
