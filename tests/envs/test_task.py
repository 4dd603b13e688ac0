from __future__ import annotations

import pytest

import envs.tasks.task
from envs import StateLayout, Task, describe_tasks, make_task, register_task, task_names
from envs.tasks.ant import Ant27Task, AntTask
from envs.tasks.halfcheetah import HalfCheetahTask


def test_layout_attribute_access_and_ranges() -> None:
    layout = StateLayout.from_sizes({"a": 2, "b": 3})
    assert layout.a == slice(0, 2) and layout.b == slice(2, 5)
    assert layout.dim == 5 and layout.size("b") == 3
    assert layout.as_ranges() == {"a": (0, 2), "b": (2, 5)}
    with pytest.raises(AttributeError, match="known slices are"):
        _ = layout.c


@pytest.mark.parametrize(
    "slices, dim",
    [({"a": slice(0, 2), "b": slice(3, 5)}, 5), ({"a": slice(0, 3), "b": slice(2, 5)}, 5), ({"a": slice(0, 2)}, 3)],
)
def test_layout_rejects_gaps_overlaps_and_wrong_dim(slices: dict[str, slice], dim: int) -> None:
    with pytest.raises(ValueError, match="StateLayout"):
        StateLayout(slices=slices, dim=dim)


def test_registry_knows_ant_and_names_the_known_tasks_on_error() -> None:
    assert "ant" in task_names()
    assert isinstance(make_task("ant"), AntTask)
    with pytest.raises(ValueError, match=r"unknown task 'nope'; known tasks are \[.*'ant'"):
        make_task("nope")


def test_register_task_refuses_a_taken_name() -> None:
    with pytest.raises(ValueError, match="already registered"):

        @register_task("ant")
        class Other(AntTask):
            pass

    assert issubclass(AntTask, Task)


def test_register_task_accepts_the_class_its_own_entry_point_names() -> None:
    assert register_task("ant")(AntTask) is AntTask and AntTask.name == "ant"


def test_a_run_time_task_is_registered_listed_and_described(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(envs.tasks.task, "_REGISTERED", {})  # a fresh run-time registry, dropped after the test

    @register_task("cheetah_copy")
    class CheetahCopy(HalfCheetahTask):
        pass

    assert CheetahCopy.name == "cheetah_copy" and "cheetah_copy" in task_names()
    assert isinstance(make_task("cheetah_copy"), CheetahCopy)
    rows = {row["name"]: row for row in describe_tasks()}
    assert rows["cheetah_copy"]["source"] == "registered"
    assert rows["cheetah_copy"]["class_path"].endswith(
        ":test_a_run_time_task_is_registered_listed_and_described.<locals>.CheetahCopy"
    )


def test_builtin_tasks_are_entry_points_with_their_dims() -> None:
    rows = {row["name"]: row for row in describe_tasks()}
    expected = {
        "ant": ("envs.tasks.ant:AntTask", 105, 8),
        "ant27": ("envs.tasks.ant:Ant27Task", 27, 8),
        "anymal": ("envs.tasks.anymal:AnymalTask", 45, 12),
        "halfcheetah": ("envs.tasks.halfcheetah:HalfCheetahTask", 18, 6),
    }
    for name, (class_path, state_dim, action_dim) in expected.items():
        assert rows[name] == {
            "name": name,
            "class_path": class_path,
            "state_dim": state_dim,
            "action_dim": action_dim,
            "source": "entry point",
        }
    assert isinstance(make_task("ant27"), Ant27Task)
