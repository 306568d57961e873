"""Picklable stand-ins for cosim.engine.master.simulate that kill their worker process (os._exit)
for the runs whose scenario override ``key`` equals ``value``: always, or only the first time
(a marker file records that it happened)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class KillWorker:
    key: str
    value: Any
    marker: str | None = None  # once: the path of the marker file; None: every time

    def __call__(self, scenario):
        from cosim.engine.master import simulate

        if scenario.overrides.get(self.key) == self.value:
            if self.marker is None:
                os._exit(3)
            if not os.path.exists(self.marker):
                Path(self.marker).write_text("killed once\n")
                os._exit(3)
        return simulate(scenario)
