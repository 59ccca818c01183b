import dataclasses
from pathlib import Path

import jsonschema
import pytest
import yaml

from hhor.config import ConfigError, FramesConfig, HandConfig, SynthesizeConfig, load_config, section, stage_config

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_config_matches_library_defaults():
    """config/config.yaml states the library defaults explicitly; the two must not drift apart."""
    config = load_config(ROOT / "config" / "config.yaml")
    for name, cls in [("hand", HandConfig), ("synthesize", SynthesizeConfig), ("frames", FramesConfig)]:
        assert stage_config(config, name) == cls(), name


def test_shipped_config_passes_schema():
    config = load_config(ROOT / "config" / "config.yaml")
    schema = yaml.safe_load((ROOT / "workflow" / "schemas" / "config.schema.yaml").read_text())
    jsonschema.validate(config, schema)
    bad = {**config, "frames": {**config["frames"], "fsp": 6}}
    with pytest.raises(jsonschema.ValidationError, match="fsp"):
        jsonschema.validate(bad, schema)


def test_profiles_only_override_known_keys():
    schema = yaml.safe_load((ROOT / "workflow" / "schemas" / "config.schema.yaml").read_text())
    base = load_config(ROOT / "config" / "config.yaml")
    for profile in sorted((ROOT / "config" / "profiles").glob("*.yaml")):
        merged = {k: {**base[k], **v} if isinstance(v, dict) else v for k, v in {**base, **load_config(profile)}.items()}
        jsonschema.validate(merged, schema)


def test_unknown_key_names_the_key():
    with pytest.raises(ConfigError, match=r"'frames\.fsp' is unknown.*fps"):
        section(FramesConfig, {"fsp": 6}, "frames")


def test_wrong_type_and_literal_are_rejected():
    with pytest.raises(ConfigError, match=r"'synthesize\.width' must be int"):
        section(SynthesizeConfig, {"width": "640"}, "synthesize")
    with pytest.raises(ConfigError, match=r"'hand\.side' must be one of"):
        section(HandConfig, {"side": "middle"}, "hand")
    assert section(SynthesizeConfig, {"fps": 25}, "synthesize").fps == 25.0
    assert section(SynthesizeConfig, {"object_size": None}, "synthesize").object_size is None


def test_load_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("frames: [1, 2\n")
    with pytest.raises(ConfigError, match="bad.yaml is not valid YAML"):
        load_config(bad)


def test_configs_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        FramesConfig().fps = 3.0
