"""``bikefmu run``'s progress bar: on a terminal (a pseudo-terminal here) it shows the run's
rows on stderr and is erased at the end; ``--quiet`` and a stderr that is not a terminal get
none; the rows counted are the run's rows, in both stepping loops."""

from __future__ import annotations

import fcntl
import os
import pty
import re
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest

from cosim import load_scenario, resolve_scenario, simulate
from cosim.engine.storage import CHUNK_ROWS

pytestmark = pytest.mark.usefixtures("project_fmu_cache")

ROOT = Path(__file__).resolve().parents[1]
#: 10 s at 1 ms: 10001 rows, three chunks
RUN = ["modified_straight_native", "--set", "experiment.stop=10", "--set",
       "experiment.step=1e-3"]


def _run_on_terminal(args: list[str], out: Path) -> tuple[int, str]:
    """``bikefmu run ARGS`` with stderr on a pseudo-terminal and the bar's delay 0: (exit
    status, what reached the terminal)."""
    code = ("import sys; import cosim.cli.run as run; run.PROGRESS_DELAY = 0.0\n"
            "from cosim.cli import main; sys.exit(main(sys.argv[1:]))")
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-c", code, "run", *args, "--output-dir",
                             str(out)], stdout=subprocess.DEVNULL, stderr=follower, env=env)
    os.close(follower)
    seen = b""
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        seen += chunk
    os.close(leader)
    return proc.wait(timeout=120), seen.decode("utf-8", "replace")


@pytest.mark.slow
def test_a_run_on_a_terminal_shows_its_rows_and_erases_the_bar(tmp_path):
    status, seen = _run_on_terminal(RUN, tmp_path)
    assert status == 0
    # the scenario's name, the share done and the rows of 10001 (tqdm's "10.0k")
    assert re.search(r"\rmodified_straight_native: +\d+%\|.*\| [\d.]+k?/10\.0k \[", seen)
    assert seen.endswith("\r") and seen.split("\r")[-2].strip() == ""  # erased at the end


@pytest.mark.slow
def test_quiet_shows_no_bar(tmp_path):
    status, seen = _run_on_terminal([*RUN, "--quiet"], tmp_path)
    assert status == 0 and seen == ""


def test_no_bar_when_stderr_is_not_a_terminal(tmp_path, capsys):
    from cosim.cli import main

    assert main(["run", *RUN, "--output-dir", str(tmp_path)]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_progress_counts_the_rows_in_chunks(loop):
    scenario = load_scenario(resolve_scenario("modified_straight_native"),
                             {"experiment.stop": 10.0, "experiment.step": 1e-3})
    chunks: list[int] = []
    res = simulate(scenario, loop=loop, progress=chunks.append)
    assert sum(chunks) == len(res) == 10001
    assert max(chunks) <= CHUNK_ROWS and len(chunks) >= 3
