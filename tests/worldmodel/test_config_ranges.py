"""Ranges declared in the schema: every int and float field of every command's config declares its valid range
(:func:`worldmodel.base.ranges.bounded`), its default lies in it, and a value outside it (below, above, NaN, an
infinity) is refused at load with one line that names the dotted key, the value and the range."""

from __future__ import annotations

import dataclasses
import math
import re
import types
from typing import Any, Union, get_args, get_origin, get_type_hints

import pytest

from envs.collection.collect import CollectConfig
from envs.collection.dataset_io import ExportConfig, ImportConfig
from mopo.diagnostics.reward_replay import ReplayConfig
from mopo.experiments.compare import CompareConfig
from mopo.experiments.pipeline import PipelineConfig
from mopo.experiments.sweep import SweepConfig
from mopo.policy.evaluate import EvaluateConfig
from mopo.policy.mopo_config import MopoConfig
from mopo.reports.film import FilmConfig
from worldmodel.base.config import load_config
from worldmodel.base.errors import ConfigError
from worldmodel.base.ranges import Range, field_range, is_integer_hint
from worldmodel.evaluation.evaluate import EvalConfig
from worldmodel.run.train_config import TrainConfig
from worldmodel.training.calibrate import CalibrateConfig
from worldmodel.truncation.schedules import TruncationConfig

# The top-level config of every command; the walk below reaches every nested section (PPO, actor, critic, model,
# data, truncation, optim, loss, log, imagination, eval, the cells engine).
COMMANDS: list[type] = [
    CollectConfig,
    ExportConfig,
    ImportConfig,
    TrainConfig,
    CalibrateConfig,
    EvalConfig,
    MopoConfig,
    EvaluateConfig,
    SweepConfig,
    CompareConfig,
    PipelineConfig,
    FilmConfig,
    ReplayConfig,
]


def _base(tp: Any) -> Any:
    """The item type of ``tp`` with ``None`` and list / tuple around it taken off (``list[int] | None`` -> int)."""
    if get_origin(tp) in (Union, types.UnionType, list, tuple):
        items = [_base(arg) for arg in get_args(tp) if arg not in (type(None), Ellipsis)]
        return items[0] if len(items) == 1 else tp
    return tp


def numeric_fields(cls: type, prefix: str = "") -> list[tuple[str, dataclasses.Field, Any]]:
    """(dotted key, field, type hint) of every int / float (or list of them) field of ``cls`` and its sections."""
    hints = get_type_hints(cls)
    found = []
    for f in dataclasses.fields(cls):
        key, hint = f"{prefix}{f.name}", hints[f.name]
        if dataclasses.is_dataclass(hint):
            found += numeric_fields(hint, f"{key}.")
        elif _base(hint) in (int, float):
            found.append((key, f, hint))
    return found


def _default(f: dataclasses.Field) -> Any:
    return f.default_factory() if f.default is dataclasses.MISSING else f.default  # type: ignore[misc]


def test_every_numeric_field_declares_a_range_its_default_lies_in() -> None:
    fields = [(cls.__name__, *entry) for cls in COMMANDS for entry in numeric_fields(cls)]
    assert len(fields) > 100  # the walk reached the nested sections
    missing = [f"{name}.{key}" for name, key, f, _ in fields if field_range(f) is None]
    assert missing == [], f"declare a range with worldmodel.base.ranges.bounded(...) for {missing}"
    for _, key, f, hint in fields:
        field_range(f).check(key, _default(f), is_integer_hint(hint))  # raises for a default out of its own range


def _bad_values(declared: Range, integer: bool) -> list[Any]:
    """Values just outside ``declared``, and NaN / infinities where the field holds floats."""
    step = 1 if integer else 0.5
    bad: list[Any] = []
    if declared.low is not None:
        bad.append(declared.low if declared.open_low else declared.low - step)
    if declared.high is not None:
        bad.append(declared.high if declared.open_high else declared.high + step)
    if not integer:
        bad.append(math.nan)
        if declared.finite:
            bad += [math.inf, -math.inf]
        elif declared.low is not None:
            bad.append(-math.inf)
    return bad


def _yaml(value: Any) -> str:
    return {math.inf: ".inf", -math.inf: "-.inf"}.get(value, ".nan" if value != value else str(value))


def _cases() -> list:
    cases = []
    for cls in COMMANDS:
        for key, f, hint in numeric_fields(cls):
            integer, is_list = is_integer_hint(hint), get_origin(_strip_none(hint)) in (list, tuple)
            for value in _bad_values(field_range(f), integer):
                override = f"{key}=[{_yaml(value)}]" if is_list else f"{key}={_yaml(value)}"
                named = f"{key}[0]" if is_list else key
                cases.append(pytest.param(cls, override, named, id=f"{cls.__name__}:{override}"))
    return cases


def _strip_none(tp: Any) -> Any:
    if get_origin(tp) in (Union, types.UnionType):
        options = [arg for arg in get_args(tp) if arg is not type(None)]
        return options[0] if len(options) == 1 else tp
    return tp


@pytest.mark.parametrize(("cls", "override", "key"), _cases())
def test_a_value_outside_its_range_is_refused_naming_the_key(cls: type, override: str, key: str) -> None:
    with pytest.raises(ConfigError) as refused:
        load_config(cls, None, [override])
    message = str(refused.value)
    assert "\n" not in message
    assert re.match(rf"{re.escape(key)} must be (an integer|a finite number|a number)", message), message
    assert message.endswith("; fix the config or override"), message


def test_the_message_names_the_key_the_value_and_the_range() -> None:
    with pytest.raises(ConfigError) as refused:
        load_config(MopoConfig, None, ["ppo.gamma=2"])
    assert str(refused.value) == "ppo.gamma must be a finite number in (0, 1], got 2.0; fix the config or override"
    with pytest.raises(ConfigError, match=r"^actor\.hidden_dims must be a non-empty list, each an integer >= 1"):
        load_config(MopoConfig, None, ["actor.hidden_dims=[]"])
    with pytest.raises(ConfigError, match=r"^imagination\.truncate_kappa must be a finite number > 0 or null, got"):
        load_config(MopoConfig, None, ["imagination.truncate_kappa=0"])


def test_where_inf_or_null_is_declared_it_is_accepted() -> None:
    config = load_config(MopoConfig, None, ["imagination.range_margin=.inf", "imagination.truncate_kappa=null"])
    assert config.imagination.range_margin == math.inf and config.imagination.truncate_kappa is None
    assert load_config(TrainConfig, None, ["model.dropout=0", "optim.grad_clip=0"]).optim.grad_clip == 0


def test_a_warm_up_longer_than_the_run_is_refused_except_without_warm_up() -> None:
    with pytest.raises(ConfigError, match=r"warm-up .* = 11\) is longer than the run \(iterations = 10\)"):
        TruncationConfig(iterations=10, warmup_single_iterations=8, warmup_full_iterations=3)
    assert TruncationConfig(iterations=11, warmup_single_iterations=8, warmup_full_iterations=3).iterations == 11
    assert TruncationConfig(mode="rwmu", iterations=10).mode == "rwmu"  # rwmu has no warm-up phases
