"""Typed configuration: dataclasses are the schema and hold the defaults, YAML and ``key=value`` override.

Every config in the package is a (nested) dataclass, and :func:`load_config` is the one loader of every command.
It stacks layers, each overriding the ones before: the schema's defaults, YAML files in order (``--config a.yaml
--config b.yaml``: b wins; a file's ``base:`` includes come before the file itself), then command-line overrides
such as ``train.iterations=20`` or ``lambdas=[0,1]``. It builds the dataclass, checking every key and value:

- an unknown key is an error that names it, where it was found and the keys that are allowed; a key the schema
  renamed (its ``RENAMED`` table, e.g. ``{"schedule": "truncation"}``) is an error that names the new key;
- a value of the wrong type, or a ``Literal`` mode that is not one of its choices, is an error that
  names the field, the expected type and the value found;
- a number outside the range its field declares (``gamma: float = bounded(0.99, 0, 1, open_low=True)``, a
  :class:`Range`) is an error that names the dotted key, the value and the range (:func:`check_ranges`);
- an alias (the schema's ``ALIASES``, e.g. ``lambda`` for ``imagination.penalty_lambda``) is mapped to its key
  within each layer, so one rule holds everywhere: a later layer wins over an earlier one, and a single layer
  that gives the alias and the key different values is an error that spells out both.

Saved configs (checkpoints, run records) written before a rename are brought up to date by :func:`upgrade`.

Nothing here mutates the caller's dicts or dataclasses; :func:`to_dict` gives back plain data that
round-trips through :func:`from_dict` (artifacts record it).
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import yaml

from worldmodel.base.errors import ConfigError
from worldmodel.base.ranges import check_ranges

T = TypeVar("T")


def from_dict(cls: type[T], data: dict[str, Any] | None, where: str = "config") -> T:
    """Builds the dataclass ``cls`` from plain data, validating keys and types.

    Args:
        cls: A dataclass type.
        data: Mapping of field names to values; missing fields keep their defaults.
        where: Human-readable location used in error messages (a file name or a dotted path).

    Raises:
        ConfigError: On unknown keys, missing required fields or values of the wrong type.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping of {cls.__name__} fields, got {type(data).__name__}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    renamed = {key: new for key, new in getattr(cls, "RENAMED", {}).items() if key in unknown}
    if renamed:
        hints_text = ", ".join(f"{key!r} is now {new!r}" for key, new in renamed.items())
        raise ConfigError(f"{where}: {hints_text} ({cls.__name__}); rename the key in the config or override")
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown} for {cls.__name__}; allowed keys are {sorted(fields)}")
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _convert(hints[name], value, f"{where}.{name}")
    missing = [
        n
        for n, f in fields.items()
        if n not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING  # type: ignore[misc]  # dataclasses' sentinel
    ]
    if missing:
        raise ConfigError(f"{where}: required key(s) {missing} of {cls.__name__} are missing")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as error:
        if isinstance(error, ConfigError):
            raise
        raise ConfigError(f"{where}: {error}") from error


def _convert(tp: Any, value: Any, where: str) -> Any:
    """Checks ``value`` against the type hint ``tp`` and returns it converted (nested dataclasses built).

    Raises:
        ConfigError: Naming ``where``, what was expected and the value found.
    """
    origin = get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return value
        return from_dict(tp, value, where)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(f"{where}: expected one of {list(choices)}, got {value!r}")
        return value
    if origin in (Union, types.UnionType):
        return _convert_union(tp, value, where)
    if origin in (list, tuple):
        return _convert_sequence(tp, value, where)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        key_tp, val_tp = get_args(tp) or (Any, Any)
        return {_convert(key_tp, k, where): _convert(val_tp, v, f"{where}.{k}") for k, v in value.items()}
    return _convert_scalar(tp, value, where)


def _convert_union(tp: Any, value: Any, where: str) -> Any:
    """``value`` as the first option of the union ``tp`` it fits (``None`` where the union allows it)."""
    options = get_args(tp)
    if value is None and type(None) in options:
        return None
    for option in options:
        if option is type(None):
            continue
        if isinstance(value, dict) and dataclasses.is_dataclass(option):
            return _convert(option, value, where)  # a mapping can only be this option: keep its own error
        try:
            return _convert(option, value, where)
        except ConfigError:
            continue
    raise ConfigError(f"{where}: {value!r} fits none of {_type_name(tp)}")


def _convert_sequence(tp: Any, value: Any, where: str) -> Any:
    """``value`` as the list or tuple ``tp``, item by item (a fixed-length tuple also by count)."""
    origin = get_origin(tp)
    if not isinstance(value, list | tuple):
        raise ConfigError(f"{where}: expected a list ({_type_name(tp)}), got {value!r}")
    args = get_args(tp)
    if origin is tuple and args and args[-1] is not Ellipsis:
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    item = args[0] if args else Any
    items = [_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
    return tuple(items) if origin is tuple else items


def _convert_scalar(tp: Any, value: Any, where: str) -> Any:
    """``value`` checked as a float, int, bool, str or Path hint; any other hint passes it through unchanged."""
    if tp is float:
        if isinstance(value, str):
            # YAML 1.1 reads "3e-4" (no dot) as a string; accept any spelling Python reads as a float.
            try:
                return float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, str | Path):
            raise ConfigError(f"{where}: expected a path, got {value!r}")
        return Path(value)
    return value


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def to_dict(config: Any) -> dict[str, Any]:
    """Plain, YAML/JSON-safe data of a config dataclass (paths become strings, tuples lists)."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, list | tuple):
            return [plain(v) for v in value]
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, Path):
            return str(value)
        return value

    return plain(config)


def parse_overrides(overrides: list[str]) -> dict[str, Any]:
    """Turns ``["a.b=3", "c=[1,2]"]`` into ``{"a": {"b": 3}, "c": [1, 2]}``; values are parsed as YAML.

    Raises:
        ConfigError: If an override is not of the form ``key=value``.
    """
    result: dict[str, Any] = {}
    for override in overrides:
        key, sep, raw = override.partition("=")
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(f"override {override!r}: expected key=value, for example train.iterations=20")
        try:
            value = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError as error:
            raise ConfigError(f"override {override!r}: value is not valid YAML ({error})") from error
        node = result
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {override!r}: {part!r} is set to a value and a mapping")
        node[leaf] = value
    return result


def merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """Recursive merge of plain dicts; ``update`` wins. Neither input is modified."""
    merged = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def read_yaml(
    path: str | Path, aliases: Mapping[str, str] | None = None, _seen: tuple[Path, ...] = ()
) -> dict[str, Any]:
    """Reads a YAML mapping, with errors that name the file.

    A top-level ``base: other.yaml`` (relative to this file), or a list of them merged in order, is read
    first and this file's keys are merged over it, so variants of a config state only what differs.
    ``aliases`` (``{alias: dotted.key}``) are mapped within each file before it is merged over its bases.

    Raises:
        ConfigError: If the file is missing, is not valid YAML, or is not a mapping.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(
            f"config file {path} does not exist; pass a YAML file, e.g. configs/ant/collect.yaml "
            "(configs/README.md lists them and how they stack)"
        )
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ConfigError(f"config file {path} is not valid YAML: {error}") from error
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: expected a mapping at the top level, got {type(data).__name__}")
    bases = data.pop("base", None)
    data = _map_aliases(data, aliases or {}, str(path))
    if bases is None:
        return data
    if isinstance(bases, str):
        bases = [bases]
    if not isinstance(bases, list) or not all(isinstance(b, str) for b in bases):
        raise ConfigError(f"config file {path}: 'base' must be a YAML path or a list of them, got {bases!r}")
    seen = (*_seen, path.resolve())
    merged: dict[str, Any] = {}
    for base in bases:
        base_path = (path.parent / base).resolve()
        if base_path in seen:
            raise ConfigError(f"config file {path}: 'base: {base}' makes a cycle of includes")
        merged = merge(merged, read_yaml(base_path, aliases, seen))
    return merge(merged, data)


ConfigFiles = str | Path | Sequence[str | Path] | None
"""One YAML path, several (later ones override earlier ones) or None."""


def config_data(
    cls: type,
    files: ConfigFiles = None,
    overrides: Sequence[str] | None = None,
    aliases: Mapping[str, str] | None = None,
    defaults: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], str]:
    """The plain data :func:`load_config` builds ``cls`` from, and where it came from (for error messages).

    Layers, each merged over the ones before: ``defaults``, then every file in order, then ``overrides``.
    Aliases (``cls.ALIASES`` unless given) are mapped to their dotted keys within each layer.

    Raises:
        ConfigError: On a missing or invalid file, a malformed override, or a layer that gives an alias and its
            key different values.
    """
    aliases = getattr(cls, "ALIASES", {}) if aliases is None else aliases
    paths = [] if files is None else [files] if isinstance(files, str | Path) else list(files)
    data = dict(defaults or {})
    for path in paths:
        data = merge(data, read_yaml(path, aliases))
    if overrides:
        data = merge(data, _map_aliases(parse_overrides(list(overrides)), aliases, "overrides"))
    where = " + ".join([*(str(path) for path in paths), *(["overrides"] if overrides else [])]) or cls.__name__
    return data, where


def load_config(
    cls: type[T],
    files: ConfigFiles = None,
    overrides: Sequence[str] | None = None,
    *,
    aliases: Mapping[str, str] | None = None,
    defaults: dict[str, Any] | None = None,
) -> T:
    """Builds ``cls`` from its defaults, ``defaults``, the YAML ``files`` in order, then ``overrides``.

    Args:
        cls: The config dataclass (the schema).
        files: YAML file(s) whose keys override the defaults; a later file overrides an earlier one.
        overrides: ``key=value`` strings (dotted keys for nested fields) applied last.
        aliases: ``{alias: dotted.key}``; defaults to ``cls.ALIASES`` (none when it has none).
        defaults: Plain data below the files (e.g. what a run recorded), above the schema's defaults.

    Raises:
        ConfigError: On a bad file, key or value (:func:`config_data`, :func:`from_dict`), or a number outside the
            range its field declares (:func:`check_ranges`).
    """
    data, where = config_data(cls, files, overrides, aliases, defaults)
    config = from_dict(cls, data, where)
    check_ranges(config)
    return config


def _map_aliases(layer: dict[str, Any], aliases: Mapping[str, str], where: str) -> dict[str, Any]:
    """``layer`` with each top-level alias moved to its dotted key; refuses an alias and key that disagree."""
    for alias, target in aliases.items():
        if alias not in layer:
            continue
        layer = dict(layer)
        value = layer.pop(alias)
        *parents, leaf = target.split(".")
        node = layer
        for part in parents:
            node[part] = dict(node.get(part) or {})
            node = node[part]
        if leaf in node and node[leaf] != value:
            raise ConfigError(
                f"{where}: {alias}={value!r} and {target}={node[leaf]!r} disagree ({alias} is an alias of {target}); "
                "give one of them"
            )
        node[leaf] = value
    return layer


def upgrade(cls: type, data: dict[str, Any]) -> dict[str, Any]:
    """Saved config data (a checkpoint's, a run record's) with keys renamed since mapped to their new names.

    Walks ``cls`` and its nested config dataclasses, applying each one's ``RENAMED`` table; data already in the
    new names comes back equal. The input is not modified.
    """
    renamed = getattr(cls, "RENAMED", {})
    hints = get_type_hints(cls)
    result = {renamed.get(key, key): value for key, value in data.items()}
    for name, value in result.items():
        tp = hints.get(name)
        if isinstance(value, dict) and dataclasses.is_dataclass(tp) and isinstance(tp, type):
            result[name] = upgrade(tp, value)
    return result


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (dotted keys, as in overrides)."""
    flat: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def changed_keys(saved: dict[str, Any], current: dict[str, Any], allowed: tuple[str, ...] = ()) -> list[str]:
    """Dotted keys whose values differ between two plain configs, leaving out those starting with ``allowed``
    (what a resumed run may change, e.g. ``run_dir`` or ``log.``)."""
    old, new = flatten(saved), flatten(current)
    return sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k) and not k.startswith(allowed))


def replace(config: T, **changes: Any) -> T:
    """A copy of ``config`` with fields changed (validated like any other input)."""
    changed = from_dict(type(config), merge(to_dict(config), changes), type(config).__name__)
    check_ranges(changed)
    return changed
