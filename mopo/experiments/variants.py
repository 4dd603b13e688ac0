"""A world-model variant as the configs name it: ``mopo train-wm`` files stacked in order, under a name.

``mopo compare`` lists variants and ``mopo pipeline`` names its world model and baseline this way. The name names
the variant in tables and its cells' run folders, so a variant whose files were reorganized keeps its folders by
keeping its name (``configs/<robot>/compare_quick.yaml``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from worldmodel.base.errors import ConfigError


@dataclass
class Variant:
    """One world-model variant of a comparison: ``mopo train-wm`` configs stacked in order, under a name."""

    name: str
    """Its name in the table and its cells' folders (``<out>/<name>_seed<s>``)."""
    config: str | list[str]
    """The config file, or the files stacked in order (a later one overrides an earlier one)."""
    overrides: list[str] = field(default_factory=list)
    """``key=value`` overrides of this variant (e.g. ``truncation.anchor=4``), before the comparison's own."""

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ConfigError(f"compare variant {self.name!r}: the name must be non-empty and hold no '/'")
        for path in self.files:
            if not Path(path).is_file():
                raise ConfigError(f"compare variant {self.name}: config file {path} does not exist")

    @property
    def files(self) -> list[str]:
        """The config files in stacking order."""
        return [self.config] if isinstance(self.config, str) else list(self.config)


VariantSpec = str | list[str] | Variant
"""A variant as written in a config: one file (named by its stem), files stacked in order (named by their stems
joined with ``+``), or a :class:`Variant` with an explicit name."""


def as_variant(spec: VariantSpec) -> Variant:
    """The :class:`Variant` a config entry describes (its name as in :data:`VariantSpec`)."""
    if isinstance(spec, Variant):
        return spec
    files = [spec] if isinstance(spec, str) else list(spec)
    if not files:
        raise ConfigError("compare: a variant is an empty list of config files; list train-wm configs")
    return Variant("+".join(Path(path).stem for path in files), files)
