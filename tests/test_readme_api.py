"""The README's "Use it from Python" snippets, run as they stand, in order, in one namespace, from a folder that holds
the repository's configs (so their run folders land in a temporary directory)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def snippets() -> list[str]:
    section = README.read_text().split("## Use it from Python\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_the_section_has_the_snippets():
    assert len(snippets()) == 3


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::UserWarning")  # the quick thresholds' ThresholdSourceWarning, which the text names
def test_the_readme_snippets_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    (tmp_path / "configs").symlink_to(README.parent / "configs")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for code in snippets():
        exec(compile(code, str(README), "exec"), namespace)
    runs = tmp_path / "runs" / "api"
    assert (runs / "wm" / "checkpoint.pt").is_file()
    assert namespace["rewards"].shape == (64,)
    assert (runs / "policy" / "exported" / "policy.pt").is_file()
    assert namespace["summary"]["iterations"] == 2
    assert len(list(runs.glob("evaluation_*.json"))) == 2  # the offline policy and the behaviour policy
