"""The README's scripting example runs as written."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def scripting_example() -> str:
    """The indented code block of the README's section "Scripting"."""
    section = README.read_text(encoding="utf-8").split("## Scripting", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"\n\n((?:    .*\n|\n)+)", section)[1]
    return "\n".join(line[4:] for line in block.splitlines())


def test_scripting_example_runs(tmp_path, monkeypatch, project_fmu_cache):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace: dict = {}
    exec(compile(scripting_example(), "README.md", "exec"), namespace)  # noqa: S102
    assert (tmp_path / "c0.png").stat().st_size > 10_000
    result = namespace["result"]  # the last run: drift 0.03 rad, the intercept adapting to it
    assert result.status == "ok" and result["time"][-1] == pytest.approx(20.0)
    assert result["controller.intercept"][-1] > result["controller.intercept"][0]
