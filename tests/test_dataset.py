from pathlib import Path

import pytest

import hhor
from hhor.data import scan_path
from hhor.dataset import is_synthetic, load_objects_sheet, object_section, parse_overrides, source_kind

ROOT = Path(__file__).resolve().parents[1]
HEADER = "id\tname\tsubset\thas_gt\tsource\n"


def test_shipped_sheet_is_35_objects_with_14_packaged_scans(tmp_path, monkeypatch):
    """The 14 objects with GT are real scans shipped in the package (9 YCB daily objects, 5 sculptures), found
    from any working directory; the 21 without GT are procedural."""
    monkeypatch.chdir(tmp_path)  # away from the checkout: a scan: source does not depend on it
    sheet = load_objects_sheet(ROOT / "config" / "objects.tsv")
    assert len(sheet) == 35
    gt = sheet[sheet.has_gt]
    assert sorted(gt.name) == sorted(
        ["YCB Orange", "YCB Lemon", "YCB Peach", "YCB Pear", "YCB Tuna Fish Can", "YCB Pudding Box", "YCB Gelatin Box",
         "YCB Tomato Soup Can", "YCB Lego Duplo", "Beethoven", "Eagle", "Jenner", "Pan", "Rhino"]
    )
    assert set(gt[gt.subset == "sculpture"].index) == {"beethoven", "eagle", "jenner", "pan", "rhino"}
    assert (gt[gt.subset == "daily"].index.str.startswith("ycb_")).sum() == 9
    assert all(source_kind(s) == "scan" and is_synthetic(s) for s in gt.source)
    package = Path(hhor.__file__).resolve().parent
    for obj, source in gt.source.items():
        path = scan_path(source)
        assert path.is_file() and path.resolve().is_relative_to(package / "data" / "objects"), (obj, path)
        assert path.parent.name.startswith("ycb_" if gt.loc[obj, "subset"] == "daily" else "scan_")
    assert (sheet[~sheet.has_gt].subset == "daily").all()
    assert "card" in sheet.index
    assert all(source_kind(s) == "procedural" for s in sheet[~sheet.has_gt].source)


def test_source_kinds(tmp_path):
    assert source_kind("scan:ycb_017_orange") == "scan" and is_synthetic("scan:ycb_017_orange")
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
        ("orange\tOrange\tdaily\ttrue\tno/such/capture", "neither scan:<name>, procedural"),
        ("orange\tOrange\tdaily\ttrue\tscan:ycb_999_nothing", "no packaged scan 'ycb_999_nothing'.*known: .*ycb_017_orange"),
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


def test_a_video_file_is_a_real_capture_and_missing_rows_can_be_skipped(tmp_path, capsys):
    (tmp_path / "clip.mp4").write_bytes(b"")
    sheet = tmp_path / "objects.tsv"
    sheet.write_text(HEADER + f"clip\tClip\tdaily\tfalse\t{tmp_path / 'clip.mp4'}\n"
                     + f"gone\tGone\tdaily\tfalse\t{tmp_path / 'gone.mp4'}\n")
    with pytest.raises(ValueError, match=r"line 3 \('gone'\): video .*gone.mp4 does not exist"):
        load_objects_sheet(sheet)
    df = load_objects_sheet(sheet, skip_missing=True)
    assert list(df.index) == ["clip"] and source_kind(df.loc["clip", "source"]) == "video"
    assert not is_synthetic(df.loc["clip", "source"])
    assert "left out (dataset.skip_missing) gone" in capsys.readouterr().err
    sheet.write_text(HEADER + f"clip\tClip\tdaily\ttrue\t{tmp_path / 'clip.mp4'}\n")
    with pytest.raises(ValueError, match="a video source has no ground truth"):
        load_objects_sheet(sheet)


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
