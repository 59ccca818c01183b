from pathlib import Path

import pytest

from hhor.dataset import is_synthetic, load_objects_sheet, object_section, parse_overrides, source_kind

ROOT = Path(__file__).resolve().parents[1]
HEADER = "id\tname\tsubset\thas_gt\tsource\n"


def test_shipped_sheet_is_the_35_hod_objects():
    sheet = load_objects_sheet(ROOT / "config" / "objects.tsv")
    assert len(sheet) == 35
    gt = sheet[sheet.has_gt]
    assert sorted(gt.name) == sorted(
        ["Orange", "Plastic Box", "Rubber Duck", "Robot", "Cat", "AirPods", "Bottle", "Case", "Pingpong",
         "Apollo", "David", "Giuliano", "Marseille", "Moliere"]
    )
    assert set(gt[gt.subset == "sculpture"].name) == {"Apollo", "David", "Giuliano", "Marseille", "Moliere"}
    assert (sheet[~sheet.has_gt].subset == "daily").all()
    assert "card" in sheet.index
    assert all(source_kind(s) == "procedural" for s in sheet.source)


def test_source_kinds(tmp_path):
    assert source_kind("procedural:orange") == "procedural"
    assert source_kind("../shared/objects/x/model.glb") == "mesh"
    assert source_kind(str(tmp_path)) == "capture"
    assert is_synthetic("scan.PLY") and not is_synthetic(str(tmp_path))


@pytest.mark.parametrize(
    "row, message",
    [
        ("Orange\tOrange\tdaily\ttrue\tprocedural:orange", "id must be a lowercase slug"),
        ("orange\tOrange\tfruit\ttrue\tprocedural:orange", "subset must be one of"),
        ("orange\tOrange\tdaily\tyes\tprocedural:orange", "has_gt must be true or false"),
        ("orange\tOrange\tdaily\ttrue\tmissing/model.glb", "mesh file missing/model.glb does not exist"),
        ("orange\tOrange\tdaily\ttrue\tno/such/capture", "neither procedural"),
    ],
)
def test_bad_rows_name_file_line_and_problem(tmp_path, row, message):
    sheet = tmp_path / "objects.tsv"
    sheet.write_text(HEADER + row + "\n")
    with pytest.raises(ValueError, match=rf"objects.tsv, line 2 .*{message}"):
        load_objects_sheet(sheet)


def test_duplicates_and_missing_columns(tmp_path):
    sheet = tmp_path / "objects.tsv"
    sheet.write_text(HEADER + "a\tA\tdaily\tfalse\tprocedural:x\n" * 2)
    with pytest.raises(ValueError, match="duplicate id"):
        load_objects_sheet(sheet)
    sheet.write_text("id\tname\n" + "a\tA\n")
    with pytest.raises(ValueError, match="lacks column"):
        load_objects_sheet(sheet)
    with pytest.raises(FileNotFoundError):
        load_objects_sheet(tmp_path / "none.tsv")


def test_real_capture_directory_row(tmp_path):
    cap = tmp_path / "mycap"
    cap.mkdir()
    sheet = tmp_path / "objects.tsv"
    sheet.write_text(HEADER + f"mine\tMine\tdaily\tfalse\t{cap}\n")
    df = load_objects_sheet(sheet)
    assert not is_synthetic(df.loc["mine", "source"]) and df.loc["mine", "has_gt"] == False  # noqa: E712


def test_per_object_overrides_are_typed_and_applied(tmp_path):
    sheet = tmp_path / "objects.tsv"
    sheet.write_text(HEADER.rstrip("\n") + "\toverrides\n"
                     + "a\tA\tdaily\tfalse\tprocedural:orange\tneus.iterations=2000; masks.grow_px=40\n"
                     + "b\tB\tdaily\tfalse\tprocedural:orange\t\n")
    df = load_objects_sheet(sheet)
    config = {"neus": {"iterations": 1000, "batch_rays": 512}, "masks": {"grow_px": 80}}
    assert object_section(config, df, "a", "neus") == {"iterations": 2000, "batch_rays": 512}
    assert object_section(config, df, "a", "masks") == {"grow_px": 40}
    assert object_section(config, df, "b", "neus") == config["neus"]
    assert config["neus"]["iterations"] == 1000  # the shared config is not modified


@pytest.mark.parametrize(
    "overrides, message",
    [
        ("neus.iters=3", "config key 'neus.iters' is unknown"),
        ("neus.iterations=many", "must be int"),
        ("dataset.only=[a]", "no config section 'dataset'"),
        ("iterations=3", "not of the form section.key=value"),
    ],
)
def test_bad_overrides_name_the_row(tmp_path, overrides, message):
    sheet = tmp_path / "objects.tsv"
    sheet.write_text(HEADER.rstrip("\n") + "\toverrides\n" + f"a\tA\tdaily\tfalse\tprocedural:orange\t{overrides}\n")
    with pytest.raises(ValueError, match=rf"objects.tsv, line 2 .*{message}"):
        load_objects_sheet(sheet)


def test_sheet_without_overrides_column_gets_empty_ones():
    sheet = load_objects_sheet(ROOT / "config" / "objects.tsv")
    assert (sheet["overrides"] == "").all()
    assert parse_overrides("") == {}
