from __future__ import annotations

import pytest

from envs import StateLayout, Task, make_task, register_task, task_names
from envs.ant import AntTask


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
