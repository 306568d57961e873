"""Read a result file back: ``bikefmu run`` writes a CSV and its sidecar, this script loads them
and summarises.

The CSV is plain (one quoted header row ``"time","plant.theta",...``, then the rows; Booleans
as 0/1), so that other tools read it as it is: here ``fmpy.util.read_csv``.  Its sidecar
``NAME.json`` says what ran; ``cosim.read_result`` reads both into the run's Result (status,
failure, metadata, units).  Prints the number of rows, the largest lean and the final
intercept.  Run: ``python examples/read_result.py [CSV]`` (default: runs the main job for 10 s
into ``results/`` first).
"""

import subprocess
import sys
from pathlib import Path

from fmpy.util import read_csv

from cosim import read_result


def main() -> None:
    if len(sys.argv) > 1:
        path = Path(sys.argv[1])
    else:
        subprocess.run([sys.executable, "-m", "cosim.cli", "run", "modified_straight",
                        "--set", "experiment.stop=10", "--output-dir", "results", "--quiet"],
                       check=True)
        path = Path("results/modified_straight.csv")
    result = read_result(path)
    theta = result["plant.theta"]
    print(f"{path}: {len(result)} rows from t = {result['time'][0]} to "
          f"{result['time'][-1]} s, status {result.status}")
    print(f"largest |lean| {max(abs(theta)):.4f} {result.units['plant.theta']}; final "
          f"intercept {result['controller.intercept'][-1]:.4f} "
          f"{result.units['controller.intercept']}")
    fmpy_rows = read_csv(path)  # the same numbers through FMPy's reader
    assert (fmpy_rows["plant.theta"] == theta).all()
    print(f"fmpy.util.read_csv: {len(fmpy_rows)} rows of {len(fmpy_rows.dtype.names)} columns")


if __name__ == "__main__":
    main()
