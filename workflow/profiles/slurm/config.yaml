# SLURM cluster, NeuS training on GPUs:
#   pip install -e ".[slurm]"     (snakemake-executor-plugin-slurm 2.6.1, the tested version)
#   snakemake --profile workflow/profiles/slurm results/table1.csv
# Run it on a login node (it calls sbatch/squeue) from a working directory every node sees. Tested on Debian's
# slurm-wlm 22.05; on a cluster without GPUs use workflow/profiles/slurm-cpu (what CI runs against a real SLURM).
executor: slurm
jobs: 50
latency-wait: 60
rerun-incomplete: true
show-failed-logs: true
# A job that fails (one that SLURM stopped at its runtime included) is submitted again, up to 3 times; a NeuS
# training then goes on from its resume.pt, saved every neus.checkpoint_every iterations.
retries: 3
# Job states from squeue, which needs no accounting database: with the plugin's default (sacct) a cluster without
# one (AccountingStorageType=accounting_storage/none, common on small clusters) loses every job ("No active jobs;
# skipping status query" for ever). squeue needs slurm.conf's MinJobAge >= 120 s (SLURM's default is 300). With
# slurmdbd accounting, sacct is fine too.
slurm-status-command: squeue
# Set for your cluster: slurm_partition (here "cpu" for every rule and "gpu" for train_neus; `sinfo -s` lists
# yours), slurm_account where your site wants one (-A), and runtime (minutes) / mem_mb within the partitions' limits.
default-resources:
  slurm_partition: "cpu"
  runtime: 120
  mem_mb: 8000
# No cpus_per_task: the plugin then asks SLURM for each rule's `threads` (1 for most rules, 2 for fit_hand).
set-resources:
  train_neus:
    # The rule's `resources: gpu=1` makes the plugin ask for `--gpus=1` (a GPU GRES on that partition); for one
    # GPU model add gpu_model: "a100". No --gres/--gpus in slurm_extra: the plugin refuses them, and 2.6.1 does so
    # silently, in its submission thread (the run hangs after "Execute 1 jobs..." with no sbatch).
    slurm_partition: "gpu"
    runtime: 240
