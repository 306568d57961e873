"""``bikefmu --version``, the lazy imports behind ``bikefmu --help``, a closed standard output
and the did-you-mean of misspelled scenario and study names."""

from __future__ import annotations

import os
import subprocess
import sys
from importlib.metadata import version

import pytest

from cosim.cli import build_parser, main
from cosim.cli.common import SUMMARIES, did_you_mean

#: the subcommand modules of cosim/cli
MODULES = [f"cosim.cli.{name}" for name in SUMMARIES]


def _python(code: str, *args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], check=False,
                          capture_output=True, text=True, timeout=120, **kwargs)


def _modules_after(argv: list[str]) -> set[str]:
    """The modules imported by ``main(argv)`` in a fresh interpreter."""
    code = ("import sys\nfrom cosim.cli import main\ntry:\n    main(sys.argv[1:])\n"
            "except SystemExit:\n    pass\nprint('\\n'.join(sys.modules), file=sys.stderr)")
    return set(_python(code, *argv).stderr.split())


def test_version_is_the_package_metadata():
    out = subprocess.run([sys.executable, "-m", "cosim.cli", "--version"], check=False,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    assert out.stdout.strip() == f"bikefmu {version('bikefmu')}"


def test_help_imports_no_subcommand_module_nor_the_numerics():
    loaded = _modules_after(["--help"])
    assert "cosim.cli" in loaded
    for name in (*MODULES, "numpy", "scipy", "fmpy", "cosim.engine", "fmu_plant", "dask"):
        assert name not in loaded, name


def test_a_subcommand_imports_its_module_only():
    loaded = _modules_after(["params", "show", "--json"])
    assert "cosim.cli.params" in loaded
    assert not [m for m in MODULES if m != "cosim.cli.params" and m in loaded]


def test_help_lists_every_subcommand_with_the_summary_of_its_full_parser(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    full = build_parser()._subparsers._group_actions[0]
    helps = {action.dest: action.help for action in full._choices_actions}
    assert helps == SUMMARIES
    for name, summary in SUMMARIES.items():
        assert f"{name} {summary}" in text


def test_import_cosim_is_lazy_and_every_public_name_resolves():
    out = _python("import sys, cosim\nprint('cosim.engine' in sys.modules)\n"
                  "print(all(callable(getattr(cosim, n)) or n == 'COMPONENT_TYPES'"
                  " for n in cosim.__all__))")
    assert out.stdout.split() == ["False", "True"], out.stderr


def test_a_closed_standard_output_ends_without_traceback():
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before anything is written
    try:
        out = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "--list"],
                             check=False, stdout=write_end, stderr=subprocess.PIPE, text=True,
                             timeout=60)
    finally:
        os.close(write_end)
    assert out.returncode == 1
    assert out.stderr == ""


@pytest.mark.parametrize("argv, message", [
    (["run", "modified_stright"],
     "modified_stright: scenario file does not exist; did you mean 'modified_straight'?"),
    (["sweep", "modifed_straight", "--set", "experiment.stop=1,2"],
     "modifed_straight: scenario file does not exist; did you mean 'modified_straight'?"),
    (["sweep", "latency", "circle_below_critcal", "--steps", "0.01", "--delays", "0"],
     ("circle_below_critcal: scenario file does not exist; did you mean "
      "'circle_below_critical'?")),
    (["export", "ssp", "straigth", "-o", "x.ssp"],
     "straigth: scenario file does not exist; did you mean 'straight'?"),
    (["montecarlo", "drift-robust"],
     "drift-robust: study file does not exist; did you mean 'drift-robustness'?"),
    (["montecarlo", "critical_speed"],
     "critical_speed: study file does not exist; did you mean 'critical-speed'?"),
])
def test_misspelled_names_get_a_suggestion(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.rstrip().endswith(message)


def test_names_far_from_every_shipped_one_get_no_suggestion(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "no_such_scenario"]) == 2
    assert capsys.readouterr().err.strip() == (
        "bikefmu run: error: no_such_scenario: scenario file does not exist")
    assert did_you_mean("zzzz", ["straight", "turn_left"]) == ""
    assert did_you_mean("turn_lfet", ["straight", "turn_left"]) == "; did you mean 'turn_left'?"
