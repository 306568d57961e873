"""Read a result file back: ``bikefmu run`` writes a CSV, this script loads it and summarises.

The CSV has one column per recorded variable (``time``, ``plant.theta``, ...); lines starting
with ``#`` are metadata and skipped.  Prints the number of rows, the largest lean and the
final intercept.  Run: ``python examples/read_result.py [CSV]`` (default: runs the main job
for 10 s into ``results/`` first).
"""

import csv
import subprocess
import sys
from pathlib import Path


def read_columns(path: Path) -> dict[str, list[float]]:
    """{column name: values} of a result CSV (metadata lines skipped)."""
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(line for line in fh if not line.startswith("#")))
    header, data = rows[0], rows[1:]
    return {name: [float(row[i]) if row[i] not in ("true", "false", "True", "False")
                   else float(row[i].lower() == "true") for row in data]
            for i, name in enumerate(header)}


def main() -> None:
    if len(sys.argv) > 1:
        path = Path(sys.argv[1])
    else:
        subprocess.run([sys.executable, "-m", "cosim.cli", "run", "modified_straight",
                        "--set", "experiment.stop=10", "--output-dir", "results", "--quiet"],
                       check=True)
        path = Path("results/modified_straight.csv")
    columns = read_columns(path)
    theta = columns["plant.theta"]
    print(f"{path}: {len(theta)} rows from t = {columns['time'][0]} to {columns['time'][-1]} s")
    print(f"largest |lean| {max(map(abs, theta)):.4f} rad; final intercept "
          f"{columns['controller.intercept'][-1]:.4f} rad")


if __name__ == "__main__":
    main()
