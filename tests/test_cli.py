"""The ``hhor`` command line: its version and the stages it lists."""

import pytest

import hhor
from hhor.cli import main


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"hhor {hhor.__version__}"
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for stage in ("synthesize", "extract-frames", "build-hand", "split-mesh", "fill-mesh", "evaluate"):
        assert stage in out
    assert "faired patches or screened Poisson" in out


def test_a_bad_config_file_is_named(tmp_path, capsys):
    assert main(["--config", str(tmp_path / "none.yaml"), "build-hand", str(tmp_path / "h.pkl")]) != 0
    assert "none.yaml" in capsys.readouterr().err
