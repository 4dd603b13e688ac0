"""The typed config loader: defaults, YAML overrides, key=value overrides, base includes, clear errors."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import pytest

from worldmodel.config import ConfigError, from_dict, load_config, parse_overrides, to_dict


@dataclass
class Inner:
    """A nested block."""

    size: int = 4
    """Number of things."""
    mode: Literal["a", "b"] = "a"
    """One of two modes."""


@dataclass
class Outer:
    """The top level."""

    inner: Inner = field(default_factory=Inner)
    """Nested block."""
    rate: float = 0.5
    """A number."""
    names: list[str] = field(default_factory=list)
    """Some names."""
    threshold: float | None = None
    """Optional number."""


def test_defaults_yaml_and_overrides_apply_in_order(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("inner:\n  size: 8\nrate: 1\n")
    config = load_config(Outer, path, ["inner.mode=b", "names=[x, y]", "threshold=0.25"])
    assert config == Outer(inner=Inner(size=8, mode="b"), rate=1.0, names=["x", "y"], threshold=0.25)
    assert isinstance(config.rate, float)


def test_round_trip_through_plain_data():
    config = Outer(inner=Inner(size=2, mode="b"), names=["n"])
    assert from_dict(Outer, to_dict(config)) == config


def test_unknown_key_names_the_key_and_the_allowed_ones(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("inner:\n  sise: 8\n")
    with pytest.raises(
        ConfigError, match=r"c.yaml.inner: unknown key\(s\) \['sise'\].*allowed keys are \['mode', 'size'\]"
    ):
        load_config(Outer, path)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("inner.mode=c", r"inner.mode: expected one of \['a', 'b'\], got 'c'"),
        ("inner.size=2.5", "inner.size: expected an integer"),
        ("rate=fast", "rate: expected a number"),
        ("names=3", "names: expected a list"),
        ("rate", "expected key=value"),
    ],
)
def test_bad_values_are_named(override, message):
    with pytest.raises(ConfigError, match=message):
        load_config(Outer, None, [override])


def test_base_include_merges_and_detects_cycles(tmp_path):
    (tmp_path / "base.yaml").write_text("rate: 2\ninner:\n  size: 3\n")
    (tmp_path / "child.yaml").write_text("base: base.yaml\ninner:\n  mode: b\n")
    assert load_config(Outer, tmp_path / "child.yaml") == Outer(inner=Inner(size=3, mode="b"), rate=2.0)
    (tmp_path / "mixin.yaml").write_text("inner:\n  size: 9\n")
    (tmp_path / "both.yaml").write_text("base: [child.yaml, mixin.yaml]\nrate: 3\n")
    assert load_config(Outer, tmp_path / "both.yaml") == Outer(inner=Inner(size=9, mode="b"), rate=3.0)
    (tmp_path / "loop.yaml").write_text("base: loop.yaml\n")
    with pytest.raises(ConfigError, match="cycle"):
        load_config(Outer, tmp_path / "loop.yaml")


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(Outer, tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1,\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(Outer, bad)


def test_parse_overrides_nests_dotted_keys():
    assert parse_overrides(["a.b=3", "a.c=x", "d=[1, 2]"]) == {"a": {"b": 3, "c": "x"}, "d": [1, 2]}
