"""What the benchmarks share: the repository root on sys.path, table headers."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def print_header(header: str, rule_extra: int = 0) -> None:
    """Print a table's header line and a rule under it (``rule_extra`` characters longer)."""
    print(header)
    print("-" * (len(header) + rule_extra))
