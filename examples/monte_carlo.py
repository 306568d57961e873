"""A Monte-Carlo study on a reduced sample: the shipped ``drift-robustness`` study for the
modified law at two wheel speeds with 3 samples per grid point (the shipped study: both laws,
four speeds, 200 samples), on an embedded Dask cluster of 2 workers.

Prints per grid point (law, omega0) the probability of each outcome class with its Wilson
95 % interval.  Run: ``python examples/monte_carlo.py``.
"""

import dataclasses

from cosim import load_study, resolve_study, run_study
from cosim.studies.outcomes import CLASSES


def main() -> None:
    study = load_study(resolve_study("drift-robustness"), samples=3)
    study = dataclasses.replace(study, grid={"components.controller.start.law": ["modified"],
                                             "components.controller.start.omega0": [6.0, 7.0]})
    run = run_study(study, workers=2, progress=False)
    keys = list(study.grid)
    for row in run.summary:
        point = ", ".join(f"{k.rsplit('.', 1)[1]} = {row[k]}" for k in keys)
        classes = "; ".join(f"{c} {row[f'p_{c}']:.2f} [{row[f'p_{c}_low']:.2f}, "
                            f"{row[f'p_{c}_high']:.2f}]" for c in CLASSES if row[f"p_{c}"] > 0)
        print(f"{point} ({row['runs']} runs): {classes}")


if __name__ == "__main__":
    main()
