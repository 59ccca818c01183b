# SLURM cluster without GPUs: everything, NeuS training included, on CPU nodes.
#   pip install -e ".[slurm]"     (snakemake-executor-plugin-slurm 2.6.1, the tested version)
#   snakemake --profile workflow/profiles/slurm-cpu results/table1.csv
# The same as workflow/profiles/slurm but for train_neus (gpu: 0, partition cpu). CI runs this profile against a
# real one-node SLURM (Debian's slurm-wlm 22.05, no accounting, no GRES: tests/slurm/, tests/test_slurm.py).
executor: slurm
jobs: 50
latency-wait: 60
rerun-incomplete: true
show-failed-logs: true
# A job that fails (one that SLURM stopped at its runtime included) is submitted again, up to 3 times; a NeuS
# training then goes on from its resume.pt, saved every neus.checkpoint_every iterations.
retries: 3
# Job states from squeue, which needs no accounting database (the plugin's default, sacct, loses every job on a
# cluster without one); it needs slurm.conf's MinJobAge >= 120 s (SLURM's default is 300).
slurm-status-command: squeue
# Set for your cluster: slurm_partition (`sinfo -s` lists yours), slurm_account where your site wants one, and
# runtime (minutes) / mem_mb within the partition's limits.
default-resources:
  slurm_partition: "cpu"
  runtime: 120
  mem_mb: 8000
# No cpus_per_task: the plugin then asks SLURM for each rule's `threads` (1 for most rules, 2 for fit_hand).
set-resources:
  train_neus:
    gpu: 0           # the rule asks for gpu=1, which the plugin turns into --gpus=1: unsatisfiable without GPUs
    slurm_partition: "cpu"
    runtime: 480     # the paper budget trains for hours on CPU; a TIMEOUT is retried from resume.pt
