# The oracle: a labelled diagnostic, never the method. Applied on top of the config to the result tree
# results/oracle/ only (workflow/rules/common.smk), so that its tables sit beside the method's:
#   snakemake --cores 2 results/table1.csv results/oracle/table1.csv
# NeuS trains on the synthetic captures' ground-truth cameras and semantic maps, which isolates the reconstruction
# from the tracking error. Do not pass this file with --configfile.
neus:
  cameras: groundtruth
  semantics: groundtruth
