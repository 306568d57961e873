"""How much of a run the plant's steer servo spends at its rate limit, and the warning when it
is most of the run.

The plant's servo (mode 'servo', ``fmu_plant.fmu.plant``) drives the steer angle with the
reference rate clip(ref_gain (delta_c - delta), +-rate_limit), delta_c the steer command
clipped to +-travel: the rate limit is active while |delta_c - delta| > band = rate_limit /
ref_gain (:meth:`fmu_plant.analysis.servo.SteerServo.band`; 0.042 rad for the shipped servo,
wn = 50 rad/s, zeta = 1, 1.047 rad/s).  The linear theory of the loop has no rate limit.

``rate_limited_fractions(scenario, result)``: for each project plant in mode 'servo' whose
``steer_command`` and ``delta`` are recorded, the fraction of the recorded communication
steps (every row but the last starts one) that start with the rate limit active, the servo
settings being the plant's start values as changed by the scenario's events from their
communication points on.

``rate_limit_warnings(scenario, result)``: one line per plant whose fraction exceeds
MOST_OF_THE_RUN = 0.5; :func:`cosim.project.simulate` (``cosim.simulate``, ``bikefmu run``)
issues each as a :class:`RateLimitWarning`.  Why a half: the fraction separates a loop that is linear, where the
limit is hit only at the start or as a growing oscillation reaches it (the shipped
``modified_straight``: 1 % of its steps, its initial command step; the unstable cells of its
latency study, started at the equilibrium: 31-46 %, the last seconds before the fall), from a
loop the limit governs ("most of the run"; the same scenario with a 20 ms lean-sensor delay:
97 %, it falls in 1.8 s although the linear theory tolerates 0.13 s): when the servo spends
more of the run at the limit than off it, the run measures the rate limit, not the loop's
latency.
"""

from __future__ import annotations

import math

import numpy as np

from fmukit.errors import BikefmuWarning


class RateLimitWarning(BikefmuWarning):
    """A plant's steer servo was at its rate limit in most of a run's steps (one line)."""


#: the warning's threshold: fraction of the run's steps started at the rate limit
MOST_OF_THE_RUN = 0.5
#: the plant settings of the servo (SteerServo.from_settings)
SERVO_SETTINGS = ("actuator_frequency", "actuator_damping", "steer_rate_limit", "steer_travel")


def _plants(scenario):
    from cosim.project import is_plant

    return [c for c in scenario.components.values() if is_plant(c)]


def _limited(scenario, comp, data: np.ndarray) -> float:
    """The fraction of comp's rows (but the last) that start a step at the rate limit; NaN if
    it is not a servo plant or the columns are not recorded."""
    from cosim.project import plant_bicycle, start_values
    from fmu_plant.analysis.servo import SteerServo

    values = start_values(comp)
    names = data.dtype.names or ()
    cmd, delta = f"{comp.name}.steer_command", f"{comp.name}.delta"
    if values.get("mode", "servo") != "servo" or cmd not in names or delta not in names \
            or len(data) < 2:
        return math.nan
    bike = plant_bicycle(values)
    t = np.asarray(data["time"], dtype=float)[:-1]
    recorded = np.asarray(data[cmd], dtype=float)[:-1], np.asarray(data[delta], dtype=float)[:-1]
    exp = scenario.experiment
    changes = [(exp.start + e.k * exp.step, s.variable, s.value) for e in scenario.events
               for s in e.settings if s.component == comp.name and s.variable in SERVO_SETTINGS]
    changes.sort(key=lambda change: change[0])  # stable: the events' order at one point
    settings = {k: values[k] for k in SERVO_SETTINGS}
    limited = np.zeros(len(t), dtype=bool)
    for i, lo in enumerate([-math.inf] + [at for at, _, _ in changes]):
        if i:
            settings[changes[i - 1][1]] = changes[i - 1][2]
        hi = changes[i][0] if i < len(changes) else math.inf
        rows = (t >= lo - 0.5 * exp.step) & (t < hi - 0.5 * exp.step)
        servo = SteerServo.from_settings(settings)
        steer, angle = (v[rows] for v in recorded)
        limited[rows] = np.abs(np.clip(steer, -servo.travel, servo.travel) - angle) > \
            servo.band(bike)
    return float(np.mean(limited))


def rate_limited_fractions(scenario, result) -> dict[str, float]:
    """{plant component name: fraction of its steps started at the rate limit} (module
    docstring), for the plants where it can be computed."""
    out = {}
    for comp in _plants(scenario):
        fraction = _limited(scenario, comp, result.data)
        if math.isfinite(fraction):
            out[comp.name] = fraction
    return out


def rate_limit_warnings(scenario, result) -> list[str]:
    """One line for each plant at its steer rate limit in more than MOST_OF_THE_RUN of the
    run's steps, naming the limit, the fraction, the run's span and its loop latency."""
    from cosim.project import start_values

    out = []
    for name, fraction in rate_limited_fractions(scenario, result).items():
        if fraction <= MOST_OF_THE_RUN:
            continue
        limit = start_values(scenario.components[name])["steer_rate_limit"]
        t = result.data["time"]
        latency = getattr(result, "loop_latency", 0.0) or 0.0
        out.append(f"{name}: the steer servo was at its rate limit (steer_rate_limit = "
                   f"{limit:g} rad/s) in {100 * fraction:.0f} % of the run's steps "
                   f"({float(t[-1] - t[0]):g} s, loop latency {latency:g} s): the rate "
                   "limit, not the loop's latency, decides this run; the linear latency "
                   "theory has none")
    return out
