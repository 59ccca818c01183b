"""Snakemake adapter for rule collect_tables: <tree>/{table1,ablation,captures}.csv, results/hand_tracking.csv."""
from itertools import product

from hhor.logs import send_stderr_to

send_stderr_to(snakemake.log[0])

from pathlib import Path

from hhor.tables import ablation_table, captures_table, hand_tracking_table, read_json, table1, write_csv

table, objects, variants = snakemake.wildcards.table, snakemake.params.objects, snakemake.params.variants
if table == "hand_tracking":
    shared = {o: read_json(p) for o, p in zip(objects, snakemake.input.shared)}
    per_frame = {o: read_json(p) for o, p in zip(objects, snakemake.input.per_frame)}
    result = hand_tracking_table(shared, per_frame, snakemake.params.sheet)
elif table == "captures":
    records = {o: {"hand": read_json(h), "frames": read_json(Path(f) / "frames.json"), "neus": read_json(n)}
               for o, h, f, n in zip(objects, snakemake.input.hand, snakemake.input.frames, snakemake.input.neus)}
    result = captures_table(records, snakemake.params.sheet)
else:
    # expand() lists the files object-major, variant-minor: the same order as product(objects, variants).
    evaluations = {key: read_json(p) for key, p in zip(product(objects, variants), snakemake.input.evaluations)}
    if table == "table1":
        result = table1(evaluations, snakemake.params.sheet, snakemake.params.sources, tuple(variants))
    else:
        result = ablation_table(evaluations, tuple(variants))
write_csv(result, snakemake.output[0])
