"""The README's two commands and its scripting example run as written.

The README's other commands (its ``console`` blocks) run in tests/test_docs.py with those of
the documentation pages.
"""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: the quick start's setup and main job, in one command
MAIN_JOB = "pip install -e . && bikefmu run modified_straight --output-dir results"


def section(title: str) -> str:
    """The text of the README's section ``## title``."""
    return README.read_text(encoding="utf-8").split(f"\n## {title}\n", 1)[1].split("\n## ", 1)[0]


def indented_blocks(text: str) -> list[str]:
    """The indented code blocks of ``text``, unindented."""
    return ["\n".join(line[4:] for line in block.splitlines()).strip()
            for block in re.findall(r"\n\n((?:    .*\n|\n)+)", text)]


def scripting_example() -> str:
    """The Python block of the README's section "Scripting"."""
    return re.search(r"```python\n(.*?)```", section("Scripting"), re.DOTALL)[1]


def test_quick_start_shows_the_two_commands():
    assert indented_blocks(section("Quick start")) == [MAIN_JOB, "bash .ci/run"]


def test_the_main_job_runs_as_shown(tmp_path, project_fmu_cache):
    """The quick start's command after the install (the package is installed: this runs in
    its test environment)."""
    install, main_job = MAIN_JOB.split(" && ")
    assert install == "pip install -e ."
    args = main_job.split()
    assert args[0] == "bikefmu"
    done = subprocess.run([sys.executable, "-m", "cosim.cli", *args[1:]], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    csv, png = tmp_path / "results" / "modified_straight.csv", tmp_path / "results" / (
        "modified_straight.png")
    rows = csv.read_text(encoding="utf-8").splitlines()
    assert len(rows) == 1 + 6001  # the header, then t = 0 to 60 s every 10 ms
    assert rows[0].split(",")[0] == '"time"'
    assert csv.with_suffix(".json").is_file()  # the metadata: its sidecar
    assert png.stat().st_size > 10_000


def test_ci_entry_point_installs_the_test_extra_and_runs_the_suite():
    script = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert 'pip install -e ".[test]"' in script and "python -m pytest -q" in script


def test_scripting_example_runs(tmp_path, monkeypatch, project_fmu_cache):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace: dict = {}
    exec(compile(scripting_example(), "README.md", "exec"), namespace)  # noqa: S102
    assert (tmp_path / "c0.png").stat().st_size > 10_000
    result = namespace["result"]  # the last run: drift 0.03 rad, the intercept adapting to it
    assert result.status == "ok" and result["time"][-1] == pytest.approx(20.0)
    assert result["controller.intercept"][-1] > result["controller.intercept"][0]


def test_readme_is_short_and_links_into_the_docs():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    assert "\n## Layout\n" in text
    for link in re.findall(r"\]\((docs/[^)#]+)", text):
        assert (ROOT / link).exists(), link
