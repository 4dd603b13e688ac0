"""Declared ranges of numeric config fields: ``gamma: float = bounded(0.99, 0, 1, open_low=True)`` puts a
:class:`Range` in the field's metadata next to its default, and :func:`check_ranges` checks every such field of a
(nested) config, naming the dotted key, the value and the range in one line. :func:`worldmodel.config.load_config`
calls it on every loaded config and each schema's ``__post_init__`` on itself, so a number is checked whether the
config came from YAML or from code; ``tests/worldmodel/test_config_ranges.py`` fails for a numeric field without
a declared range.
"""

from __future__ import annotations

import dataclasses
import math
import types
from typing import Any, Union, get_args, get_origin, get_type_hints

from worldmodel.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class Range:
    """The values a numeric config field accepts; declared next to the field with :func:`bounded`.

    NaN is always refused. The kind (integer or number) comes from the field's type hint; a list field's Range holds
    for each item.
    """

    low: float | None = None
    """Lower bound (None: none)."""
    high: float | None = None
    """Upper bound (None: none)."""
    open_low: bool = False
    """``low`` itself is refused (``> low`` instead of ``>= low``)."""
    open_high: bool = False
    """``high`` itself is refused."""
    finite: bool = True
    """False also accepts an infinity inside the bounds (e.g. a margin where ``inf`` disables a check)."""
    none: bool = False
    """None is accepted (an optional field's "off")."""
    nonempty: bool = False
    """A list field needs at least one item."""
    words: tuple[str, ...] = ()
    """Strings accepted besides the numbers (``truncation.threshold: conformal``)."""

    def describe(self, integer: bool) -> str:
        """``an integer >= 1``, ``a finite number in (0, 1]``, ``a number >= 0 (inf allowed)``, ``... or null``."""
        kind = "an integer" if integer else "a finite number" if self.finite else "a number"
        low, high = (None if b is None else f"{b:g}" for b in (self.low, self.high))
        if low is not None and high is not None:
            bounds = f" in {'(' if self.open_low else '['}{low}, {high}{')' if self.open_high else ']'}"
        elif low is not None:
            bounds = f" {'>' if self.open_low else '>='} {low}"
        elif high is not None:
            bounds = f" {'<' if self.open_high else '<='} {high}"
        else:
            bounds = ""
        extra = " (inf allowed)" if not (integer or self.finite) else ""
        words = "".join(f", {word!r}" for word in self.words)
        return f"{kind}{bounds}{extra}{words}{' or null' if self.none else ''}"

    def admits(self, value: Any, integer: bool) -> bool:
        """Whether the single value ``value`` lies in this range (and is of the kind)."""
        if value is None:
            return self.none
        if isinstance(value, str):
            return value in self.words
        if isinstance(value, bool) or not isinstance(value, int if integer else int | float):
            return False
        if math.isnan(value) or (self.finite and math.isinf(value)):
            return False
        if self.low is not None and (value <= self.low if self.open_low else value < self.low):
            return False
        return self.high is None or (value < self.high if self.open_high else value <= self.high)

    def check(self, key: str, value: Any, integer: bool) -> None:
        """Refuses ``value`` of the config key ``key`` (a list: each item) outside this range.

        Raises:
            ConfigError: One line naming the key (``actor.hidden_dims[0]`` for an item), the value and the range.
        """
        if isinstance(value, list | tuple):
            if self.nonempty and not value:
                raise ConfigError(
                    f"{key} must be a non-empty list, each {self.describe(integer)}, got []; fix the config or override"
                )
            for index, item in enumerate(value):
                self.check(f"{key}[{index}]", item, integer)
            return
        if not self.admits(value, integer):
            shown = value if isinstance(value, int | float) and not isinstance(value, bool) else repr(value)
            raise ConfigError(f"{key} must be {self.describe(integer)}, got {shown}; fix the config or override")


def bounded(
    default: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    open_low: bool = False,
    open_high: bool = False,
    finite: bool = True,
    none: bool = False,
    nonempty: bool = False,
    words: tuple[str, ...] = (),
) -> Any:
    """A dataclass field with ``default`` and its declared :class:`Range` (a list default is copied per instance).

    Example: ``gamma: float = bounded(0.99, 0, 1, open_low=True)`` accepts (0, 1];
    ``hidden_dims: list[int] = bounded([256, 128], low=1, nonempty=True)`` needs widths >= 1;
    ``threshold: float | Literal["conformal"] | None = bounded(None, low=0, none=True, words=("conformal",))`` also
    takes the word.
    """
    declared = Range(low, high, open_low, open_high, finite, none, nonempty, words)
    metadata = {"range": declared}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def field_range(field: dataclasses.Field) -> Range | None:
    """The :class:`Range` declared for a dataclass field, or None."""
    return field.metadata.get("range")


def is_integer_hint(tp: Any) -> bool:
    """Whether the type hint ``tp`` holds integers: ``int``, ``int | None``, ``list[int]``, ``tuple[int, ...]``."""
    if get_origin(tp) in (Union, types.UnionType, list, tuple):
        return any(is_integer_hint(arg) for arg in get_args(tp) if arg not in (type(None), Ellipsis))
    return tp is int


_HINTS: dict[type, dict[str, Any]] = {}


def check_ranges(config: Any, prefix: str = "") -> None:
    """Checks every field of the config dataclass ``config`` that declares a :class:`Range`, recursing into nested
    config dataclasses (and lists of them).

    Args:
        config: A config dataclass instance.
        prefix: The dotted key of ``config`` in the command's config (``ppo``; empty at the top level).

    Raises:
        ConfigError: Naming the first value out of its range by its dotted key (``ppo.gamma``), the value and the
            range.
    """
    cls = type(config)
    if cls not in _HINTS:
        _HINTS[cls] = get_type_hints(cls)
    for f in dataclasses.fields(config):
        key = f"{prefix}.{f.name}" if prefix else f.name
        value = getattr(config, f.name)
        declared = field_range(f)
        if declared is not None:
            declared.check(key, value, is_integer_hint(_HINTS[cls][f.name]))
        elif dataclasses.is_dataclass(value) and not isinstance(value, type):
            check_ranges(value, key)
        elif isinstance(value, list | tuple):
            for index, item in enumerate(value):
                if dataclasses.is_dataclass(item) and not isinstance(item, type):
                    check_ranges(item, f"{key}[{index}]")
