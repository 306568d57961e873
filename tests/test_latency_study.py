"""The latency study done right: the growth-rate classifier on synthetic envelopes, the
default grid and start derived from the theory, the steer servo's rate-limit fraction and
warning, and ``bikefmu sweep latency modified_straight`` with no option against the theory.

Synthetic envelopes: e(t) = a e^{sigma t} cos(w t) at the two frequencies of the shipped
loop (w = 0.62 rad/s, its lean-intercept mode; w = 7 rad/s, the mode a delay destabilises),
60 s sampled at 10 ms like the shipped scenario; the fit must find sigma and the classifier
must decide each side of its margin ln(2) / 30 s = 0.0231 1/s.
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cosim import RateLimitWarning, load_scenario, resolve_scenario, simulate, studies
from cosim.cli import main
from cosim.rate_limit import MOST_OF_THE_RUN, rate_limit_warnings, rate_limited_fractions
from cosim.studies.growth import GrowthRate, envelope_growth_rate, margin

T = np.arange(0.0, 60.0 + 0.005, 0.01)
SPAN = 30.0  # the fitted later half of a 60 s run
ROOT = Path(__file__).resolve().parents[1]


def row(t, e, status="ok", fallen=False):
    rate, span = envelope_growth_rate(t, e)
    return {"status": status, "fallen": fallen, "growth_rate": rate, "fit_span": span}


# -- the classifier ---------------------------------------------------------------------------

@pytest.mark.parametrize("w", [0.62, 7.0])
@pytest.mark.parametrize("sigma", [-0.3, -0.08, 0.03, 0.08])
def test_growth_rate_of_synthetic_oscillations(sigma, w):
    a0 = 1e-3 * math.exp(-max(sigma, 0.0) * 60.0)  # at most 1e-3 rad at the end
    e = a0 * np.exp(sigma * T) * np.cos(w * T + 0.4)
    rate, span = envelope_growth_rate(T, e)
    assert span == pytest.approx(SPAN, abs=0.02)
    assert rate == pytest.approx(sigma, abs=0.004 if w > 1.0 else 0.012)


def test_growth_rate_of_a_monotonic_decay():
    rate, span = envelope_growth_rate(T, 0.005 * np.exp(-0.3 * T))
    assert rate == pytest.approx(-0.3, rel=1e-6) and span == pytest.approx(SPAN, abs=0.02)


def test_decay_below_the_rounding_floor_shortens_the_fit():
    """e^{-t} reaches 1e-9 of its start at ln(1e9) = 20.7 s: the signal part ends there and the
    fitted span is its later half, 10.4 s; the rate is still -1 1/s."""
    rate, span = envelope_growth_rate(T, 0.005 * np.exp(-T) * np.cos(7.0 * T))
    assert span == pytest.approx(0.5 * math.log(1e9), abs=0.05)
    assert rate == pytest.approx(-1.0, abs=0.01)


@pytest.mark.parametrize("factor, expected", [(-1.5, "stable"), (-0.5, "undecided"),
                                              (0.5, "undecided"), (1.5, "unstable")])
@pytest.mark.parametrize("w", [0.62, 7.0])
def test_classifier_on_each_side_of_its_margin(factor, expected, w):
    m = margin(SPAN)
    assert m == pytest.approx(math.log(2.0) / 30.0)
    e = 1e-3 * np.exp(factor * m * T) * np.cos(w * T)
    assert studies.classify(row(T, e)) == expected


def test_the_transient_is_not_what_is_classified():
    """A large fast-decaying transient over a small growing mode: |e| ends 4 orders below its
    start (a 'did it decay over the run' test says stable), the rate after the transient is
    the growing mode's."""
    e = 0.05 * np.exp(-2.0 * T) * np.cos(7.0 * T) + 1e-7 * np.exp(0.05 * T) * np.cos(0.62 * T)
    assert abs(e[-1]) < 1e-4 * abs(e[0])
    r = row(T, e)
    assert r["growth_rate"] == pytest.approx(0.05, abs=0.01)
    assert studies.classify(r) == "unstable"


def test_fall_and_failure():
    t = np.arange(0.0, 2.0, 0.01)
    growing = 0.005 * np.exp(2.0 * t) * np.cos(7.0 * t)
    assert studies.classify(row(t, growing, "failed", fallen=True)) == "unstable"
    assert studies.classify(row(t, growing, "failed")) == "unstable"  # grew, then failed
    decaying = 0.005 * np.exp(-2.0 * t) * np.cos(7.0 * t)
    assert studies.classify(row(t, decaying, "failed")) == "failed"


def test_the_evaluation_takes_the_larger_of_lean_and_intercept_rates():
    data = np.zeros(len(T), dtype=[("time", "f8"), ("plant.theta", "f8"),
                                   ("controller.intercept", "f8")])
    data["time"] = T
    data["plant.theta"] = 0.1 + 1e-3 * np.exp(-0.4 * T) * np.cos(7.0 * T)
    data["controller.intercept"] = 0.12 + 1e-3 * np.exp(-0.1 * T) * np.cos(0.62 * T)
    rate, span = GrowthRate(0.1, 0.12).rate(data)
    assert rate == pytest.approx(-0.1, abs=0.012) and span == pytest.approx(SPAN, abs=0.02)
    linear = GrowthRate(0.1, None).rate(data)  # the linear law: the intercept is not fitted
    assert linear[0] == pytest.approx(-0.4, abs=0.004)


# -- the defaults from the theory -------------------------------------------------------------

@pytest.mark.usefixtures("project_fmu_cache")
def test_default_grid_and_start_of_modified_straight():
    """Critical delays 0.13, 0.12, 0.12 s at h = 10, 20, 40 ms (d* = 13, 6, 3 steps; a
    regression pin of the theory): delays to 1.5 x 0.13 = 0.195 s in steps of 40 ms.  The
    servo's band rate_limit / ref_gain = 1.047 / 25 = 0.04188 rad, so the perturbation is
    0.5 x 0.04188 / 4 = 0.005235 rad."""
    path = resolve_scenario("modified_straight")
    loop = studies.loop_parameters(load_scenario(path))
    assert loop.servo.band(loop.bike) == pytest.approx(1.047 / 25.0, rel=1e-12)
    assert studies.default_perturbation(loop) == pytest.approx(0.005235, rel=1e-12)
    critical = [float(studies.critical_delays(loop, [7.0], h)[0]) for h in (0.01, 0.02, 0.04)]
    assert critical == pytest.approx([0.13, 0.12, 0.12])
    steps, delays = studies.default_grid(path)
    assert steps == [0.01, 0.02, 0.04]
    assert delays == [0.0, 0.04, 0.08, 0.12, 0.16, 0.2]


# -- the rate limit ---------------------------------------------------------------------------

def _servo_rows(scenario, errors, t):
    data = np.zeros(len(t), dtype=[("time", "f8"), ("plant.steer_command", "f8"),
                                   ("plant.delta", "f8")])
    data["time"], data["plant.delta"] = t, 0.1
    data["plant.steer_command"] = 0.1 + errors
    return SimpleNamespace(data=data, loop_latency=0.0)


@pytest.mark.usefixtures("project_fmu_cache")
def test_rate_limited_fraction_counts_steps_beyond_the_band(tmp_path):
    """Band 0.04188 rad: steer errors of 0.05 rad start a rate-limited step, 0.03 rad do not;
    the last row starts no step.  An event that lifts the limit at t = 1 s ends the count."""
    t = np.arange(0.0, 2.0 + 0.005, 0.01)  # 201 rows, 200 steps
    errors = np.where(np.arange(len(t)) % 5 < 3, 0.05, -0.03)  # 3 of every 5 beyond the band
    errors[-1] = 1.0
    scenario = load_scenario(resolve_scenario("modified_straight"), {"experiment.stop": 2.0})
    fraction = rate_limited_fractions(scenario, _servo_rows(scenario, errors, t))["plant"]
    assert fraction == pytest.approx(0.6)
    assert fraction > MOST_OF_THE_RUN
    [line] = rate_limit_warnings(scenario, _servo_rows(scenario, errors, t))
    assert "steer_rate_limit = 1.047 rad/s" in line and "60 %" in line
    text = resolve_scenario("modified_straight").read_text().replace(
        "[experiment]", '[[events]]\nat = 1.0\nset = { "plant.steer_rate_limit" = inf }\n\n'
                        "[experiment]")
    path = tmp_path / "lifted.toml"
    path.write_text(text)
    lifted = load_scenario(path, {"experiment.stop": 2.0})
    assert rate_limited_fractions(lifted, _servo_rows(lifted, errors, t))["plant"] == \
        pytest.approx(0.3)  # the first 100 steps only
    assert rate_limit_warnings(lifted, _servo_rows(lifted, errors, t)) == []


def _bikefmu(*args, cwd):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300, check=False)


@pytest.mark.usefixtures("project_fmu_cache")
def test_run_warns_when_a_sensor_delay_drives_the_servo_into_its_rate_limit(tmp_path):
    """A 20 ms lean-sensor delay on the shipped scenario falls in 1.8 s with the servo at its
    rate limit in 97 % of the steps; the shipped scenario itself is at the limit only in its
    initial command step (about 1 % of the steps) and gets no warning."""
    delayed = _bikefmu("run", "modified_straight", "--set", "connections.0.delay=0.02",
                       "--output-dir", str(tmp_path), "--quiet", cwd=tmp_path)
    assert delayed.returncode == 1
    warning = [line for line in delayed.stderr.splitlines() if "warning" in line]
    assert len(warning) == 1
    assert warning[0].startswith("bikefmu run: warning: plant: the steer servo was at its rate "
                                 "limit (steer_rate_limit = 1.047 rad/s) in 9")
    plain = _bikefmu("run", "modified_straight", "--output-dir", str(tmp_path), "--quiet",
                     cwd=tmp_path)
    assert plain.returncode == 0 and "warning" not in plain.stderr
    scenario = load_scenario(resolve_scenario("modified_straight"),
                             {"connections.0.delay": 0.02})
    with pytest.warns(RateLimitWarning, match="rate limit"):
        result = simulate(scenario)
    assert rate_limited_fractions(scenario, result)["plant"] > 0.9
    plain_scenario = load_scenario(resolve_scenario("modified_straight"))
    plain_result = simulate(plain_scenario)
    assert rate_limited_fractions(plain_scenario, plain_result)["plant"] < 0.05


# -- the default study against the theory -----------------------------------------------------

def run_cli(argv):
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.dask
@pytest.mark.slow
@pytest.mark.usefixtures("project_fmu_cache")
def test_default_latency_sweep_of_modified_straight_agrees_with_the_theory(tmp_path, capsys):
    """No option but the workers: the default grid (3 steps x 6 delays), started at the
    equilibrium, classified from the growth rate.  Every cell away from the predicted boundary
    (|ln(rho) / h| > 2 ln(2) / 30 s = 0.046 1/s) agrees, and at least 90 % of all cells; both
    classes occur.  On 2 workers of a 2-core machine: 35 s, 70 s with the FMUs still to build."""
    start = time.monotonic()
    status = run_cli(["sweep", "latency", "modified_straight", "--workers", "2", "--quiet",
                      "--output-dir", str(tmp_path)])
    elapsed = time.monotonic() - start
    out = capsys.readouterr().out
    assert status == 0, out
    assert "grid: steps 0.01, 0.02, 0.04 s x delays 0, 0.04, 0.08, 0.12, 0.16, 0.2 s" in out
    assert "lean perturbed by 0.00524 rad" in out
    with (tmp_path / "modified_straight_latency.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 18
    assert {r["near_boundary"] for r in rows} <= {"0", "1"}  # the tables' Booleans
    away = [r for r in rows if r["near_boundary"] == "0"]
    assert away
    for r in away:
        assert r["agree"] == "1", r
    agree = sum(r["agree"] == "1" for r in rows)
    assert agree >= 0.9 * len(rows)
    assert {r["observed"] for r in away} == {"stable", "unstable"}
    for r in rows:
        if r["observed"] == "stable":  # the measured rate is the predicted one
            assert float(r["growth_rate"]) == pytest.approx(float(r["predicted_rate"]),
                                                            abs=0.05), r
            assert float(r["rate_limited_fraction"]) == 0.0
    assert f"18 cells: co-simulation agrees with the prediction in {agree}; " \
           f"{len(away)}/{len(away)} away from the predicted boundary" in out
    assert elapsed < 120.0
