"""Vectorised critical speed of parameter-set arrays and the critical-speed Monte Carlo
(fmu_plant.analysis.uncertainty), against the scalar analysis and the first-order bound."""

from dataclasses import replace

import numpy as np
import pytest

from cosim.cli import main
from cosim.studies.critical_speed import critical_speed_study
from cosim.studies.sampling import RelativeUniform
from fmu_plant.analysis.sensitivity import DEFAULT_GAMMAS, sensitivity
from fmu_plant.analysis.stability import critical_speed, critical_speed_coefficients
from fmu_plant.analysis.uncertainty import (
    KEYS,
    critical_speed_coefficients_batch,
    critical_speeds,
    parameter_arrays,
    valid_mask,
)
from fmu_plant.model.params import FIELD_INFO, BicycleParameters, ParameterError, benchmark, paper
from fmu_plant.model.whipple import Bicycle

NAMES = {info.key: info.name for info in FIELD_INFO}
STUDY_VARIABLES = {k: RelativeUniform(g) for k, g in DEFAULT_GAMMAS.items()}


def perturbed(params, n, scale, seed, valid_only=True):
    """n parameter sets, each parameter off by up to ``scale`` (relative) from ``params``."""
    rng = np.random.default_rng(seed)
    nominal = params.to_dict()
    m = 8 * n
    values = {k: nominal[k] * (1.0 + scale * rng.uniform(-1.0, 1.0, m)) for k in KEYS}
    keep = np.nonzero(valid_mask(values) if valid_only else np.ones(m, dtype=bool))[0][:n]
    assert len(keep) == n
    return {k: v[keep] for k, v in values.items()}


@pytest.mark.parametrize("params", [paper(), benchmark()], ids=["paper", "benchmark"])
def test_vectorised_critical_speed_equals_the_scalar_analysis(params):
    values = perturbed(params, 60, 0.02, 1)
    a, b = critical_speed_coefficients_batch(values)
    for j in range(60):
        bike = Bicycle(BicycleParameters(**{NAMES[k]: float(values[k][j]) for k in KEYS}))
        a0, b0 = critical_speed_coefficients(bike)
        assert a[j] == pytest.approx(a0, rel=1e-12) and b[j] == pytest.approx(b0, rel=1e-12)
        for c1 in (-1.0, -4.0, -10.0):
            w = critical_speeds(a[j:j + 1], b[j:j + 1], c1)[0]
            assert w == pytest.approx(critical_speed(bike, c1).omega_c, rel=1e-12)


def test_chunks_and_stable_gains():
    values = perturbed(paper(), 9000, 0.01, 2)  # more than one chunk
    a, b = critical_speed_coefficients_batch(values)
    a1, b1 = critical_speed_coefficients_batch({k: v[8990:] for k, v in values.items()})
    assert np.array_equal(a[8990:], a1) and np.array_equal(b[8990:], b1)
    assert np.isnan(critical_speeds(np.array([1.0]), np.array([-10.0]), -2.0)[0])
    with pytest.raises(ValueError, match="c1 < 0"):
        critical_speeds(a, b, 0.5)


def test_valid_mask_is_the_parameter_validation():
    values = perturbed(paper(), 400, 0.3, 3, valid_only=False)
    values["I_s_xz"] = np.linspace(-0.4, 0.4, 400)  # also breaks positive definiteness
    values["lambda"][:5] = 1.6
    mask = valid_mask(values)
    assert 0 < mask.sum() < 400
    for j in range(400):
        try:
            BicycleParameters(**{NAMES[k]: float(values[k][j]) for k in KEYS})
            ok = True
        except ParameterError:
            ok = False
        assert mask[j] == ok, j


def test_parameter_arrays_fill_in_the_nominal_set():
    full = parameter_arrays(paper(), {"w": np.array([1.0, 1.1])})
    assert list(full["w"]) == [1.0, 1.1] and list(full["c"]) == [0.046, 0.046]
    with pytest.raises(ValueError, match="unknown"):
        parameter_arrays(paper(), {"wheelbase": np.array([1.0])})


def test_study_against_the_first_order_bound_of_the_paper_set():
    """paper, c1 = -4: omega_c = 6.267 rad/s, bound 0.0407 -> [6.012, 6.523]; the exact
    omega_c of every sampled set inside it, its vertices reach a little past it."""
    study = critical_speed_study(paper(), STUDY_VARIABLES, [-4.0, -1.0, -10.0], 3000, 20240401)
    row = study.summary()[0]
    s = sensitivity(paper(), -4.0)
    assert row["omega_c"] == pytest.approx(s["omega_c"], rel=1e-12)
    assert row["omega_c"] == pytest.approx(6.267, abs=5e-4)
    assert row["bound"] == pytest.approx(s["bound"], rel=1e-12)
    assert row["bound"] == pytest.approx(0.0407, abs=5e-5)
    assert (row["bound_low"], row["bound_high"]) == pytest.approx((6.012, 6.523), abs=5e-4)
    assert row["fraction_outside"] == 0.0
    assert 6.012 < row["min"] < 6.15 and 6.40 < row["max"] < 6.523
    assert row["max_rel_deviation"] < row["bound"]
    assert 0.0 < row["corners_outside"] < 0.01 and row["corner_max"] > row["bound_high"]
    # every vertex of the box is within 1.5 bounds: the first-order bound is nearly sharp
    assert row["corner_min"] > row["omega_c"] * (1 - 1.5 * row["bound"])
    assert row["fraction_invalid"] == pytest.approx(0.74, abs=0.03)  # I_yy <= 2 I_xx
    for r in study.summary():  # the sampled spread grows with |c1| like the bound
        assert r["fraction_outside"] == 0.0
    assert study.summary()[2]["bound"] > study.summary()[0]["bound"] > study.summary()[1]["bound"]


def test_redrawn_study_has_only_valid_sets():
    study = critical_speed_study(paper(), STUDY_VARIABLES, [-4.0], 500, 1, invalid="redraw")
    assert study.valid.all() and study.attempts.max() > 0
    assert np.all(study.values["I_r_yy"] <= 2.0 * paper().I_r_xx * (1 + 1e-12))


def test_study_without_relative_variables_has_no_bound():
    from cosim.studies.sampling import Uniform
    study = critical_speed_study(replace(paper()), {"w": Uniform(0.9, 1.0)}, [-4.0], 50, 1)
    assert np.isnan(study.bound[0]) and study.corners.size == 0


def test_cli_critical_speed_study(tmp_path, capsys):
    assert main(["montecarlo", "critical-speed", "--samples", "2000", "--output-dir",
                 str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "c1 = -4: omega_c = 6.2674 rad/s, first-order [6.0120, 6.5227]" in out
    lines = (tmp_path / "critical-speed_samples.csv").read_text().splitlines()
    assert len(lines) == 2001 and lines[0].split(",")[-1] == '"omega_c"'
    summary = (tmp_path / "critical-speed_summary.csv").read_text().splitlines()
    assert len(summary) == 11  # the gains -1 ... -10
    for name in ("critical-speed_histogram.png", "critical-speed_gains.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
