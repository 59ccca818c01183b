# Local run: snakemake --profile workflow/profiles/default results/table1.csv
cores: 2
resources:
  - gpu=0
printshellcmds: true
show-failed-logs: true
rerun-incomplete: true
