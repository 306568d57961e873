"""The documentation: it builds with warnings as errors, its generated reference pages are
fresh, every command it shows runs and prints what it shows, and every example runs.

Commands are the ``console`` blocks of README.md and of every page under docs/: each line
``$ COMMAND`` runs in bash (in a fresh directory per page, the commands of a page in order),
the lines after it are output that must appear in order in what it prints (stdout and stderr;
``...`` elides lines, or the part of a line it stands in), and a line ``(exit status N)``
gives the expected exit status (default 0).  Shell blocks that are shown but not run
(``sh``) must say why in a ``<!-- not run: REASON -->`` comment just above them.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import pytest

pytestmark = pytest.mark.slow  # builds the site and runs every command the docs show

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted([ROOT / "README.md", *DOCS.rglob("*.md")])
#: seconds one shown command may take (they are chosen to take well under 30 s)
COMMAND_TIMEOUT = 180

FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```$", re.MULTILINE | re.DOTALL)
EXIT = re.compile(r"^\(exit status (\d+)\)$")


def _gen_reference():
    spec = importlib.util.spec_from_file_location("gen_reference", DOCS / "gen_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Command(NamedTuple):
    """A shown command, the output lines shown after it and its expected exit status."""

    text: str
    expected: list[str]
    status: int


def commands(page: Path) -> list[Command]:
    """The commands of the ``console`` blocks of ``page``."""
    out: list[Command] = []
    for match in FENCE.finditer(page.read_text(encoding="utf-8")):
        if match[1] != "console":
            continue
        for line in match[2].splitlines():
            if line.startswith("$ "):
                out.append(Command(line[2:], [], 0))
            elif not out:
                raise AssertionError(f"{page}: console block output before any command")
            elif EXIT.match(line):
                out[-1] = out[-1]._replace(status=int(EXIT.match(line)[1]))
            elif line.strip():
                out[-1].expected.append(line)
    return out


def _normal(text: str) -> str:
    return " ".join(text.split())


def missing_output(expected: list[str], printed: str) -> str | None:
    """The first expected line not found, in order, in ``printed`` (None: all found)."""
    lines = [_normal(line) for line in printed.splitlines()]
    at = 0
    for want in expected:
        if want.strip() == "...":
            continue
        parts = [_normal(p) for p in want.split("...")]
        for i in range(at, len(lines)):
            pos = 0
            for part in parts:
                pos = lines[i].find(part, pos)
                if pos < 0:
                    break
                pos += len(part)
            if pos >= 0:
                at = i + 1
                break
        else:
            return want
    return None


def _runner_env(tmp_path: Path) -> dict[str, str]:
    """The environment of a shown command: ``bikefmu`` and ``python`` are this checkout's
    code under this interpreter; figures without a display."""
    bin_dir = tmp_path / "_bin"
    bin_dir.mkdir()
    for name, target in (("bikefmu", f'exec "{sys.executable}" -m cosim.cli "$@"'),
                         ("python", f'exec "{sys.executable}" "$@"')):
        script = bin_dir / name
        script.write_text(f"#!/bin/sh\n{target}\n")
        script.chmod(0o755)
    env = dict(os.environ, MPLBACKEND="Agg", NO_MKDOCS_2_WARNING="1")
    env["PATH"] = f"{bin_dir}{os.pathsep}{env['PATH']}"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


def test_every_page_has_its_commands_parsed():
    """The pages that show commands to run (a guard against a block the parser misses)."""
    shown = {p.relative_to(ROOT).as_posix() for p in PAGES if commands(p)}
    for page in ("README.md", "docs/getting-started.md", "docs/tutorials/main-job.md",
                 "docs/tutorials/latency-study.md", "docs/tutorials/monte-carlo.md",
                 "docs/how-to/parameter-sets.md", "docs/how-to/scenarios.md"):
        assert page in shown, page


def test_shell_blocks_not_run_say_why():
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for match in FENCE.finditer(text):
            if match[1] in ("bash", "shell", "sh-session"):
                pytest.fail(f"{page}: a {match[1]} block: use console (run by the tests) or "
                            "sh with <!-- not run: REASON -->")
            if match[1] == "sh":
                before = text[:match.start()].rstrip().splitlines()[-1]
                assert re.fullmatch(r"<!-- not run: .+ -->", before), (
                    f"{page}: sh block without a <!-- not run: REASON --> line above it")


def test_the_output_check_can_fail():
    printed = "modified_straight: ok, 6001 rows\nwrote a.csv\nwrote b.png\n"
    assert missing_output(["modified_straight: ok, ...", "...", "wrote b.png"], printed) is None
    assert missing_output(["wrote b.png", "wrote a.csv"], printed) == "wrote a.csv"  # order
    assert missing_output(["modified_straight: failed..."], printed) is not None


@pytest.mark.usefixtures("project_fmu_cache")
@pytest.mark.parametrize("page", [p for p in PAGES if commands(p)],
                         ids=lambda p: p.relative_to(ROOT).as_posix())
def test_shown_commands_run_and_print_what_is_shown(page, tmp_path):
    env = _runner_env(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    (work / "examples").symlink_to(ROOT / "examples")
    for command in commands(page):
        done = subprocess.run(["bash", "-o", "pipefail", "-c", command.text], cwd=work, env=env,
                              capture_output=True, text=True, timeout=COMMAND_TIMEOUT,
                              check=False)
        printed = done.stdout + done.stderr
        assert done.returncode == command.status, (
            f"{page.name}: $ {command.text}\nexit status {done.returncode}, shown "
            f"{command.status}\n{printed[-3000:]}")
        missing = missing_output(command.expected, printed)
        assert missing is None, (f"{page.name}: $ {command.text}\nshown but not printed: "
                                 f"{missing!r}\nprinted:\n{printed[-3000:]}")


def test_docs_build_with_warnings_as_errors(tmp_path):
    site = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(site)], cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, NO_MKDOCS_2_WARNING="1"), check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "WARNING" not in done.stderr, done.stderr
    cli = (site / "reference" / "cli" / "index.html").read_text(encoding="utf-8")
    assert "bikefmu sweep latency" in cli and "--start-at-equilibrium" in cli
    assert (site / "figures" / "modified_straight.png").stat().st_size > 10_000


def test_reference_pages_are_fresh(monkeypatch):
    """The committed reference pages are what docs/gen_reference.py writes now."""
    monkeypatch.setenv("COLUMNS", "100")
    gen = _gen_reference()
    committed = (DOCS / "reference" / "cli.md").read_text(encoding="utf-8")
    python = re.search(r"docs/gen_reference.py with (Python \S+):", committed)
    assert python, "reference/cli.md names no Python version in its header"
    if python[1] != gen.PYTHON:
        pytest.skip(f"the pages were generated with {python[1]}, this is {gen.PYTHON}: "
                    "argparse's help and the signatures are formatted differently")
    stale = [path.relative_to(ROOT).as_posix() for path, text in gen.generate().items()
             if not path.exists() or path.read_text(encoding="utf-8") != text]
    assert not stale, f"{stale} are stale: regenerate with python docs/gen_reference.py"


def test_reference_names_every_loader_key_and_refuses_an_undocumented_one(monkeypatch):
    from cosim.engine import loading
    from cosim.studies import montecarlo

    gen = _gen_reference()
    scenario = gen.scenario_page()
    for keys in (loading._TOP_KEYS, loading._EXPERIMENT_KEYS, loading._CONNECTION_KEYS,
                 loading._OUTPUT_KEYS):
        for key in keys:
            assert f"| {key} |" in scenario, key
    study = gen.study_page()
    for keys in montecarlo._KEYS.values():
        for key in keys:
            assert f"| {key} |" in study, key
    assert "| outcomes.tail | float | s | 20.0 |" in study
    monkeypatch.setattr(loading, "_EXPERIMENT_KEYS", (*loading._EXPERIMENT_KEYS, "jitter"))
    with pytest.raises(SystemExit, match="jitter"):
        gen.scenario_page()


def _defaults(page: str) -> dict[str, str]:
    """{"SECTION KEY": the default column} of every key table of a generated format page
    (SECTION: the heading of its table)."""
    out, section = {}, ""
    for line in page.splitlines():
        if line.startswith("## "):
            section = line[3:].replace("`", "")
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        if line.startswith("| ") and len(cells) == 6 and cells[0] not in ("key", "---"):
            out[f"{section} {cells[0]}"] = cells[3]
    return out


MINIMAL_SCENARIO = """\
[components.plant]
type = "plant"
[components.controller]
type = "controller"
[[connections]]
from = "plant.theta_measured"
to = "controller.theta_measured"
[experiment]
stop = 1.0
"""


@pytest.mark.usefixtures("project_fmu_cache")
def test_documented_scenario_defaults_are_the_loaders(tmp_path):
    """A scenario with only the required keys, loaded: every default the reference states."""
    from cosim import load_scenario_text

    gen = _gen_reference()
    d = _defaults(gen.scenario_page())
    scenario = load_scenario_text(MINIMAL_SCENARIO, tmp_path / "minimal.toml")
    exp, conn, out = scenario.experiment, scenario.connections[0], scenario.outputs
    assert scenario.description == "" and d["top level description"] == '""'
    assert (exp.start, exp.step, f'"{exp.coupling}"') == (
        float(d["experiment start"]), float(d["experiment step"]), d["experiment coupling"])
    assert exp.order == ("plant", "controller") and d["experiment order"] == "declaration order"
    assert (conn.delay, conn.delay_steps) == (float(d["connections[i] delay"]),
                                              int(d["connections[i] delay_steps"]))
    assert scenario.components["plant"].step_multiple == int(d["components.NAME step_multiple"])
    assert (out.csv, out.plot) == (None, None)  # NAME.csv, NAME.png in the output directory
    assert d["outputs csv"] == '"NAME.csv"' and d["outputs plot"] == '"NAME.png"'
    recorded = {f"{c.name}.{v.name}" for c in scenario.components.values()
                for v in c.variables.values() if v.causality in ("input", "output")}
    assert set(out.variables) == recorded and d["outputs variables"] == "every input and output"


def test_documented_study_defaults_are_the_loaders(tmp_path):
    from cosim import load_study

    gen = _gen_reference()
    d = _defaults(gen.study_page())
    cosim_, critical = 'kind = "cosimulation"', 'kind = "critical-speed"'
    path = tmp_path / "minimal.toml"
    path.write_text('scenario = "modified_straight"\nsamples = 1\n', encoding="utf-8")
    study = load_study(path)
    assert (f'"{study.kind}"', study.seed, f'"{study.invalid}"') == (
        d[f"{cosim_} kind"], int(d[f"{cosim_} seed"]), d[f"{cosim_} invalid"])
    assert study.grid == {} and study.fixed == {} and study.random == {}
    assert f'"{study.histogram}"' == d["[outcomes] and [plots] plots.histogram"]
    path.write_text('kind = "critical-speed"\nsamples = 1\n', encoding="utf-8")
    study = load_study(path)
    assert (f'"{study.invalid}"', f'"{study.params}"', study.c1) == (
        d[f"{critical} invalid"], d[f"{critical} params"], float(d[f"{critical} c1"]))
    assert study.c1_scan == (study.c1,) and d[f"{critical} c1_scan"] == "[c1]"


def test_variable_reference_has_every_variable_with_its_unit_and_start():
    import fmu_controller
    import fmu_plant

    page = (DOCS / "reference" / "variables.md").read_text(encoding="utf-8")
    for title, variables in (("BicyclePlant.fmu", fmu_plant.VARIABLES),
                             ("SteeringController.fmu", fmu_controller.VARIABLES)):
        section = page.split(f"## `{title}`", 1)[1].split("\n## ", 1)[0]
        rows = [line for line in section.splitlines() if line.startswith("| `")]
        assert len(rows) == len(variables), title
        for variable, row in zip(variables, rows, strict=True):
            cells = [c.strip() for c in row.strip("|").split(" | ")]
            assert cells[0] == f"`{variable.name}`"
            assert cells[1:4] == [variable.causality, variable.variability, variable.type]
            assert cells[4].split(" (")[0] == (variable.unit or "")  # and the display unit
            if isinstance(variable.start, float):
                assert float(cells[5]) == variable.start
            for cell, bound in zip(cells[6:8], (variable.minimum, variable.maximum)):
                assert (cell == "") if bound is None else float(cell) == bound
        assert ("`deg`" in section or "rad (deg)" in section) and "### Enumeration `" in section


# --- the examples -------------------------------------------------------------------------

def _numbers(pattern: str, text: str) -> list[float]:
    return [float(x) for x in re.findall(pattern, text)]


def _check_scripted_run(out: str) -> None:
    pairs = re.findall(r"final intercept (\S+) rad \(cancelling: (\S+)\)", out)
    assert len(pairs) == 2
    for got, want in pairs:  # c0~ -> -c1 drift within 30 s (1 % of it)
        assert float(got) == pytest.approx(float(want), rel=1e-2)


def _check_read_result(out: str) -> None:
    assert "1001 rows from t = 0.0 to 10.0 s, status ok" in out
    assert "fmpy.util.read_csv: 1001 rows of 22 columns" in out  # the CSV as FMPy reads it
    lean, = _numbers(r"largest \|lean\| (\S+) rad", out)
    assert 0.02 <= lean < 0.5  # starts at 0.02 rad, a real transient, does not fall


def _check_latency_sweep(out: str) -> None:
    assert "4 of 4 delays agree with the theory" in out
    rho = _numbers(r"rho = (\S+)", out)
    assert len(rho) == 4 and rho[0] < 1.0 < rho[-1]


def _check_monte_carlo(out: str) -> None:
    assert "law = modified, omega0 = 7.0 (3 runs): straight 1.00" in out
    assert "law = modified, omega0 = 6.0 (3 runs): weave 1.00" in out


#: each example and what it must print
EXAMPLES = {"scripted_run.py": _check_scripted_run, "read_result.py": _check_read_result,
            "latency_sweep.py": _check_latency_sweep, "monte_carlo.py": _check_monte_carlo}


def test_every_example_is_checked():
    assert sorted(p.name for p in (ROOT / "examples").glob("*.py")) == sorted(EXAMPLES)


@pytest.mark.usefixtures("project_fmu_cache")
@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_example_runs(name, tmp_path):
    env = _runner_env(tmp_path)
    done = subprocess.run([sys.executable, str(ROOT / "examples" / name)], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=COMMAND_TIMEOUT,
                          check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    EXAMPLES[name](done.stdout)


def test_no_page_points_into_a_missing_file():
    """Paths of the repository named in backquotes on the pages exist (docs move with the
    code)."""
    missing = []
    for page in PAGES:
        for path in re.findall(r"`((?:examples|benchmarks|docs)/[\w./-]+\.(?:py|md|png))`",
                               page.read_text(encoding="utf-8")):
            if not (ROOT / path).exists():
                missing.append(f"{page.relative_to(ROOT)}: {path}")
    assert not missing
