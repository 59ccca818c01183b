# Shared by all rules: config and objects-sheet validation, wildcard constraints, input functions.
import re
from pathlib import Path

from snakemake.exceptions import WorkflowError
from snakemake.utils import validate

from hhor.dataset import is_synthetic, load_objects_sheet, object_section, source_kind
from hhor.trees import METHOD_TREE, ORACLE_TREE, oracle_overlay, refuse_groundtruth_inputs
from hhor.video import find_background, require_video


validate(config, schema="../schemas/config.schema.yaml")

SHEET = load_objects_sheet(config["dataset"]["objects"], config["dataset"].get("skip_missing", False))
validate(SHEET.assign(has_gt=SHEET["has_gt"].astype(bool)), schema="../schemas/objects.schema.yaml")

_only = config["dataset"].get("only") or []
_unknown = sorted(set(_only) - set(SHEET.index))
if _unknown:
    raise ValueError(f"dataset.only names unknown object id(s) {', '.join(_unknown)} (not in {config['dataset']['objects']})")
OBJECTS = [o for o in SHEET.index if not _only or o in _only]
SYNTHETIC = [o for o in SHEET.index if is_synthetic(SHEET.loc[o, "source"])]
SYNTHETIC_ROOT = config["dataset"]["synthetic_root"]


def _alternatives(ids):
    return "|".join(re.escape(i) for i in ids) or "(?!)"


wildcard_constraints:
    obj=_alternatives(SHEET.index),
    syn=_alternatives(SYNTHETIC),


def capture_dir(obj):
    """Directory holding the capture of an object: rendered (synthetic) or given (real)."""
    source = SHEET.loc[obj, "source"]
    return f"{SYNTHETIC_ROOT}/{obj}" if is_synthetic(source) else source


def capture_inputs(wildcards):
    """Video and background of an object; synthetic ones are produced by synthesize_capture. A capture without a
    background photo fails in its own extract_frames job (naming what is missing), not while the DAG is built."""
    root = capture_dir(wildcards.obj)
    if is_synthetic(SHEET.loc[wildcards.obj, "source"]):
        return {"video": f"{root}/video.mp4", "bg": f"{root}/bg.png"}
    if source_kind(SHEET.loc[wildcards.obj, "source"]) == "video":  # a video alone: the background is estimated
        return {"video": SHEET.loc[wildcards.obj, "source"]}
    video = require_video(root)
    background = find_background(root)
    return {"video": str(video)} | ({"bg": str(background)} if background is not None else {})


# Result trees. results/ is the method: every stage from the video alone (tracked cameras, estimated maps). The
# labelled diagnostic results/oracle/ applies config/profiles/oracle.yaml on top (NeuS on the synthetic captures'
# ground-truth cameras and maps), so both tables can be built side by side.
ORACLE_PROFILE = Path(workflow.basedir) / "config" / "profiles" / "oracle.yaml"
TREES = {METHOD_TREE: {}, ORACLE_TREE: oracle_overlay(ORACLE_PROFILE)}


def _validate_objects():
    """Each object's config in each tree (the sheet's overrides, the tree's overlay) against the schema, whose
    ranges the typed config does not check: ``neus.iterations=-5`` in a row stops here, naming the object."""
    sections = [k for k in config if isinstance(config[k], dict)]
    for tree, overlay in TREES.items():
        # without overrides every row of a tree has the same config: check the tree once, then the rows with overrides
        plain = next((o for o in SHEET.index if not SHEET.loc[o, "overrides"]), None)
        for obj in SHEET.index:
            if not SHEET.loc[obj, "overrides"] and (not overlay or obj != plain):
                continue  # config.yaml itself is validated above
            merged = {**config, **{name: object_section(config, SHEET, obj, name, overlay) for name in sections}}
            try:
                validate(merged, schema="../schemas/config.schema.yaml")
            except WorkflowError as err:
                where = f"object {obj!r}'s overrides in {config['dataset']['objects']}" if SHEET.loc[obj, "overrides"] else ORACLE_PROFILE
                cause = err.__context__  # jsonschema's ValidationError: where and what
                what = f"{'.'.join(map(str, cause.path))}: {cause.message}" if hasattr(cause, "path") else str(err)
                raise ValueError(f"{where} ({tree}/): {what}") from None


_validate_objects()


wildcard_constraints:
    tree="|".join(re.escape(t) for t in TREES),


def object_config(obj, name, tree=METHOD_TREE):
    """Config section ``name`` for object ``obj`` in result tree ``tree``: config.yaml (+ profiles), the tree's
    overlay (the oracle profile), then the sheet's per-object overrides. Outside the oracle tree a setting that
    feeds ground truth into the reconstruction is refused."""
    values = object_section(config, SHEET, obj, name, TREES[tree])
    if tree != ORACLE_TREE:
        refuse_groundtruth_inputs(name, values, f"object {obj!r} in {tree}/", ORACLE_PROFILE)
    return values


def params_of(name):
    """Params function giving a rule the object's config section ``name`` in its tree (so an override reruns that
    object only)."""
    return lambda wc: object_config(wc.obj if hasattr(wc, "obj") else wc.syn, name, getattr(wc, "tree", METHOD_TREE))


def require_synthetic(obj, setting):
    """Stop with an error when ``setting`` (a ground-truth input) is asked of a real capture, which has none."""
    if obj not in SYNTHETIC:
        raise ValueError(f"object {obj!r} is a real capture ({capture_dir(obj)}) without ground truth: {setting} needs a "
                         f"synthetic capture; results/ (the method) needs none, results/oracle/ is for synthetic captures only")
