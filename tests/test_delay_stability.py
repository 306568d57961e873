"""The co-simulated loop against the sampled-data theory as a function of the connection delay.

The linear law (c1 = -4) with the servo plant, no rate limit and no drift, started at its
equilibrium (upright) with a 1e-4 rad lean: the envelope growth rate of the lean, at a delay
of d communication steps of theta_measured, against ln(rho(d)) / h of
``fmu_plant.analysis.sampled_loop`` (rho the spectral radius of the sampled loop), and the critical
delay d* (the largest stable d) at two speeds.  A master that delayed by another number of
steps than configured (e.g. every delay doubled) moves the rates and d* far outside the
tolerances.
"""

from __future__ import annotations

import math

import pytest

from cosim import load_scenario, resolve_scenario, simulate
from cosim.studies.metrics import envelope_rate
from fmu_controller.laws import ControlLaw
from fmu_plant import Bicycle, SteerServo, paper
from fmu_plant.analysis import sampled_loop as theory

H, C1 = 0.01, -4.0
pytestmark = pytest.mark.usefixtures("project_fmu_cache")


def _law(omega0):
    return ControlLaw("linear", c1=C1, c0=0.0, omega0=omega0)


def _model(omega0):
    return theory.loop_model(Bicycle(paper()), _law(omega0), SteerServo(wn=50.0, zeta=1.0))


def _cosim_rate(omega0: float, delay_steps: int) -> float:
    overrides = {"components.plant.start.gyro_drift": 0.0,
                 "components.plant.start.theta0": 1e-4,
                 "components.plant.start.steer_rate_limit": math.inf,
                 "components.controller.start.omega0": omega0,
                 "components.controller.start.c1": C1,
                 "connections.0.delay_steps": delay_steps,
                 "experiment.step": H, "experiment.stop": 20.0}
    result = simulate(load_scenario(resolve_scenario("straight"), overrides))
    assert result.status == "ok", result.reason
    rate, peaks = envelope_rate(result["time"], result["plant.theta"])
    assert peaks >= 10
    return rate


@pytest.mark.parametrize("omega0, expected_critical", [(7.0, 14), (9.0, 8)])
def test_critical_delay_and_growth_rates_follow_the_theory(omega0, expected_critical):
    A, B, C = _model(omega0)
    critical = theory.critical_delay_steps(A, B, C, _law(omega0), H)
    assert critical == expected_critical  # a regression pin of the theory at these settings
    for d in (critical - 2, critical, critical + 1):
        rho = theory.closed_loop_spectral_radius(A, B, C, _law(omega0), H, d)
        predicted = math.log(rho) / H
        measured = _cosim_rate(omega0, d)
        assert measured == pytest.approx(predicted, rel=0.1, abs=0.03), (omega0, d)
        # the co-simulated boundary is the theory's, within one communication step
        assert (measured < 0.0) == (d <= critical), (omega0, d, measured)
