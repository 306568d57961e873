"""The command line of a code generator: write the generated files, or check that they are fresh."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path

#: the repository root: generated files are named relative to it
ROOT = Path(__file__).resolve().parents[1]


def run(outputs: Callable[[], dict[Path, str]], description: str,
        argv: Sequence[str] | None = None) -> int:
    """Write every ``{path: text}`` of ``outputs()``; with ``--check`` compare instead.

    Returns the exit status: 0, or 1 with ``--check`` when a committed file is stale.
    """
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--check", action="store_true", help="exit 1 if a committed file is stale")
    args = parser.parse_args(argv)
    stale = 0
    for path, text in outputs().items():
        name = path.relative_to(ROOT)
        if args.check:
            fresh = path.exists() and path.read_text(encoding="utf-8") == text
            stale += not fresh
            print(f"{name}: {'fresh' if fresh else 'STALE'}")
        else:
            path.write_text(text, encoding="utf-8")
            print(f"wrote {name} ({len(text.splitlines())} lines)")
    return 1 if stale else 0
