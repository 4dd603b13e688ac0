"""The typed config loader: defaults, stacked YAML files, key=value overrides, base includes, aliases, renamed keys,
clear errors."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import pytest

from worldmodel.base.config import from_dict, load_config, parse_overrides, to_dict, upgrade
from worldmodel.base.errors import ConfigError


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


@dataclass
class Renamed:
    """A schema with an alias and a renamed block."""

    ALIASES: ClassVar[dict[str, str]] = {"lam": "inner.size"}
    RENAMED: ClassVar[dict[str, str]] = {"old": "inner"}

    inner: Inner = field(default_factory=Inner)
    """Nested block (``old`` before it was renamed)."""
    rate: float = 0.5
    """A number."""


def test_files_stack_in_order_then_overrides(tmp_path):
    (tmp_path / "a.yaml").write_text("rate: 1\ninner:\n  size: 2\n")
    (tmp_path / "b.yaml").write_text("inner:\n  size: 3\n  mode: b\n")
    files = [tmp_path / "a.yaml", tmp_path / "b.yaml"]
    assert load_config(Outer, files) == Outer(inner=Inner(size=3, mode="b"), rate=1.0)
    assert load_config(Outer, files[::-1]) == Outer(inner=Inner(size=2, mode="b"), rate=1.0)
    assert load_config(Outer, files, ["inner.size=7"]).inner.size == 7
    assert load_config(Outer, files, defaults={"rate": 9, "names": ["d"]}) == Outer(Inner(3, "b"), 1.0, ["d"])


def test_an_alias_maps_within_each_layer_and_a_later_layer_wins(tmp_path):
    (tmp_path / "a.yaml").write_text("inner:\n  size: 2\n")
    (tmp_path / "b.yaml").write_text("lam: 5\n")
    assert load_config(Renamed, tmp_path / "b.yaml").inner.size == 5
    assert load_config(Renamed, [tmp_path / "a.yaml", tmp_path / "b.yaml"]).inner.size == 5
    assert load_config(Renamed, [tmp_path / "b.yaml", tmp_path / "a.yaml"]).inner.size == 2
    assert load_config(Renamed, tmp_path / "b.yaml", ["inner.size=6"]).inner.size == 6  # the override wins
    assert load_config(Renamed, tmp_path / "a.yaml", ["lam=8"]).inner.size == 8
    (tmp_path / "child.yaml").write_text("base: a.yaml\nlam: 4\n")  # a file wins over its base
    assert load_config(Renamed, tmp_path / "child.yaml").inner.size == 4
    (tmp_path / "both.yaml").write_text("lam: 5\ninner:\n  size: 2\n")
    with pytest.raises(ConfigError, match=r"both.yaml: lam=5 and inner.size=2 disagree"):
        load_config(Renamed, tmp_path / "both.yaml")
    with pytest.raises(ConfigError, match=r"overrides: lam=1 and inner.size=3 disagree"):
        load_config(Renamed, None, ["lam=1", "inner.size=3"])
    assert load_config(Renamed, None, ["lam=3", "inner.size=3"]).inner.size == 3  # agreeing is no conflict


def test_a_renamed_key_is_refused_with_its_new_name_and_upgraded_in_saved_data():
    with pytest.raises(ConfigError, match="'old' is now 'inner'"):
        load_config(Renamed, None, ["old.size=3"])
    saved = {"old": {"size": 3, "mode": "b"}, "rate": 2.0}
    assert from_dict(Renamed, upgrade(Renamed, saved)) == Renamed(Inner(3, "b"), 2.0)
    assert upgrade(Renamed, to_dict(Renamed())) == to_dict(Renamed())  # current data is unchanged
    assert saved == {"old": {"size": 3, "mode": "b"}, "rate": 2.0}  # and the input is not modified
