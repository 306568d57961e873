"""Mutation testing of the core modules: ``python tests/mutation.py [NAME ...]``.

Runs ``mutmut run`` (its configuration: ``[tool.mutmut]`` of pyproject.toml, the modules and
the tests that exercise them in process) on two workers, every test session with the project
FMUs of one cache kept across the sessions (``$BIKEFMU_TEST_CACHE``, default
``.cache-bikefmu/mutation``), so no mutant rebuilds them; then prints, per mutated module,
the mutants, the killed ones (:data:`KILLED`), the survivors and the score killed / mutants.
``NAME ...`` (mutant names or patterns, as ``mutmut run`` takes them) runs only those;
``--score`` prints the table of the last run without running.  mutmut keeps its results in
``mutants/`` and runs again only what changed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: the exit codes of a mutant's test session that count as detected: a test failed (1), the
#: session was interrupted (2: a collection error, or a KeyboardInterrupt raised by the mutated
#: code, e.g. SimulationInterrupted; no one presses Ctrl-C in these runs), pytest's internal
#: error (3), a timeout (24, 36, 152, 255) or a crash (-9, -11)
KILLED = {1, 2, 3, 24, -24, 36, 152, 255, -9, -11}


def scores(mutants: Path = ROOT / "mutants") -> list[tuple[str, int, int, int]]:
    """(module, mutants, killed, survived) per mutated module of the last run."""
    out = []
    for meta in sorted(mutants.rglob("*.py.meta")):
        codes = json.loads(meta.read_text(encoding="utf-8"))["exit_code_by_key"].values()
        checked = [c for c in codes if c is not None]
        killed = sum(c in KILLED for c in checked)
        out.append((str(meta.relative_to(mutants))[:-5], len(checked), killed,
                    sum(c == 0 for c in checked)))
    return out


def report(rows: list[tuple[str, int, int, int]]) -> str:
    """The table of :func:`scores` with a total line; score = killed / mutants."""
    lines = [f"{'module':30} {'mutants':>8} {'killed':>8} {'survived':>8} {'score':>7}"]
    total = [sum(r[i] for r in rows) for i in (1, 2, 3)]
    for name, n, killed, survived in [*rows, ("total", *total)]:
        score = f"{100.0 * killed / n:6.1f}%" if n else "     -"
        lines.append(f"{name:30} {n:8d} {killed:8d} {survived:8d} {score:>7}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if argv != ["--score"]:
        cache = os.environ.get("BIKEFMU_TEST_CACHE") or str(ROOT / ".cache-bikefmu" / "mutation")
        env = os.environ | {"BIKEFMU_TEST_CACHE": cache, "BIKEFMU_CACHE": cache}
        run = subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", "2",
                              *argv], cwd=ROOT, env=env, check=False)
        if run.returncode != 0:
            return run.returncode
    print(report(scores()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
