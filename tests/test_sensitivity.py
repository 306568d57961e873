"""Sensitivity indices of the critical speed and the tolerance bound."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest

from fmu_plant.analysis.sensitivity import (
    DEFAULT_GAMMAS,
    PARAMETER_KEYS,
    load_gammas,
    sensitivity,
)
from fmu_plant.analysis.stability import critical_speed
from fmu_plant.model.params import get_parameters
from fmu_plant.model.whipple import Bicycle

C1 = -4.0
LENGTHS = ("w", "c", "R_r", "x_s", "z_s", "x_h", "z_h", "R_f")
MASSES = ("m_r", "m_s", "m_h", "m_f")
INERTIAS = tuple(k for k in PARAMETER_KEYS if k.startswith("I_"))
NAMES = {"lambda": "lambda_"}


def _name(key):
    return NAMES.get(key, key)


@pytest.fixture(scope="module", params=["paper", "benchmark"])
def result(request):
    params = get_parameters(request.param)
    return params, sensitivity(params, C1)


def test_default_gammas():
    assert len(DEFAULT_GAMMAS) == 15
    assert len(PARAMETER_KEYS) == 25 and "g" not in PARAMETER_KEYS
    assert DEFAULT_GAMMAS["x_h"] == 0.025
    assert DEFAULT_GAMMAS["I_r_yy"] == DEFAULT_GAMMAS["I_f_yy"] == 0.2
    assert {k for k, g in DEFAULT_GAMMAS.items() if g == 0.05} == {"x_s", "z_s", "z_h"}


def test_result_structure(result):
    params, r = result
    assert r["omega_c"] == critical_speed(Bicycle(params), C1).omega_c
    assert list(r["indices"]) == list(DEFAULT_GAMMAS)
    assert set(r["all_indices"]) == set(PARAMETER_KEYS)
    bound = sum(abs(r["indices"][k]) * g for k, g in DEFAULT_GAMMAS.items())
    assert r["bound"] == pytest.approx(bound, rel=1e-15)
    assert r["omega_c_range"] == pytest.approx([r["omega_c"] * (1 - bound),
                                                r["omega_c"] * (1 + bound)], rel=1e-15)
    assert 0 < r["bound"] < 0.2


def test_step_size(result):
    params, r = result
    other = sensitivity(params, C1, rel_step=2e-5)
    for key in PARAMETER_KEYS:
        assert other["all_indices"][key] == pytest.approx(r["all_indices"][key], abs=1e-5)


def test_index_against_secant(result):
    """The dominant index against a plain secant with a larger relative step."""
    params, r = result
    h = 1e-3
    up = critical_speed(Bicycle(replace(params, R_r=params.R_r * (1 + h))), C1).omega_c
    dn = critical_speed(Bicycle(replace(params, R_r=params.R_r * (1 - h))), C1).omega_c
    secant = (up - dn) / (2 * h * r["omega_c"])
    assert r["all_indices"]["R_r"] == pytest.approx(secant, abs=1e-5)


def test_dimensional_sum_rules(result):
    """Lengths x (1+e), inertias x (1+e)^2, masses and g fixed: omega_c x (1+e)^-1/2, so
    sum_lengths L + 2 sum_inertias L = -1/2; masses and inertias x k: omega_c unchanged."""
    params, r = result
    L = r["all_indices"]
    assert sum(L[k] for k in LENGTHS) + 2 * sum(L[k] for k in INERTIAS) == pytest.approx(
        -0.5, abs=1e-6)
    assert sum(L[k] for k in MASSES) + sum(L[k] for k in INERTIAS) == pytest.approx(0, abs=1e-6)
    # the rule itself, by a finite scaling of the parameter set
    e = 0.1
    scaled = replace(params, **{_name(k): getattr(params, _name(k)) * (1 + e) for k in LENGTHS},
                     **{k: getattr(params, k) * (1 + e) ** 2 for k in INERTIAS})
    w = critical_speed(Bicycle(scaled), C1).omega_c
    assert w == pytest.approx(r["omega_c"] / math.sqrt(1 + e), rel=1e-12)


def test_gravity_index():
    r = sensitivity(get_parameters("paper"), C1, gammas={"g": 0.01})
    assert r["indices"]["g"] == pytest.approx(0.5, abs=1e-8)
    assert r["bound"] == pytest.approx(0.005, abs=1e-10)
    assert "g" not in r["independent"] and "g" not in r["all_indices"]


def test_independent_parameters(result):
    """omega_c does not depend on the saddle and head inertias nor on the wheels' diametral
    inertias (they multiply lean/steer accelerations or yaw-rate products that vanish
    in the omega0^2 and static terms at upright); the spin inertias do enter (gyroscopic)."""
    params, r = result
    expected = ["I_r_xx", "I_s_xx", "I_s_yy", "I_s_zz", "I_s_xz",
                "I_h_xx", "I_h_yy", "I_h_zz", "I_h_xz", "I_f_xx"]
    assert r["independent"] == expected
    for key in PARAMETER_KEYS:
        if key not in expected:
            assert abs(r["all_indices"][key]) > 1e-4, key
    # a large change of all of them (kept physical) leaves omega_c exactly in place
    changed = replace(params, **{k: getattr(params, k) * 1.3 for k in expected})
    assert critical_speed(Bicycle(changed), C1).omega_c == pytest.approx(r["omega_c"],
                                                                            rel=1e-12)


def test_zero_valued_parameters():
    params = replace(get_parameters("paper"), I_s_xz=0.0, c=0.0)
    r = sensitivity(params, C1)
    assert set(r["zero_valued"]) == {"I_s_xz", "c"}
    assert r["all_indices"]["c"] == 0.0 and r["indices"]["c"] == 0.0
    assert abs(r["zero_valued"]["c"]) > 1.0  # rad/s per m: trail matters
    assert "c" not in r["independent"]
    assert "I_s_xz" in r["independent"]


# -- tolerance files -----------------------------------------------------------------------
def test_load_gammas_toml_json(tmp_path):
    toml = tmp_path / "g.toml"
    toml.write_text('w = 0.02\nlambda = 0.01\nI_f_yy = 0\n', encoding="utf-8")
    assert load_gammas(toml) == {"w": 0.02, "lambda": 0.01, "I_f_yy": 0.0}
    js = tmp_path / "g.json"
    js.write_text(json.dumps(DEFAULT_GAMMAS), encoding="utf-8")
    gammas = load_gammas(js)
    assert gammas == DEFAULT_GAMMAS
    r = sensitivity(get_parameters("paper"), C1, gammas=load_gammas(toml))
    assert list(r["indices"]) == ["w", "lambda", "I_f_yy"]


@pytest.mark.parametrize("text, match", [
    ('w = 0.01\nlambda_ = 0.01\n', "lambda_"),
    ('w = 0.01\nwheelbase = 0.01\n', "wheelbase"),
    ('w = -0.01\n', "w"),
    ('w = nan\n', "finite"),
    ('w = inf\n', "finite"),
    ('w = true\n', "not a real number"),
    ('w = "0.01"\n', "not a real number"),
    ('w = [\n', "invalid TOML"),
])
def test_load_gammas_rejects(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError, match=match):
        load_gammas(path)


def test_load_gammas_bad_files(tmp_path):
    path = tmp_path / "g.yaml"
    path.write_text("w: 0.01\n", encoding="utf-8")
    with pytest.raises(ValueError, match="unsupported"):
        load_gammas(path)
    path = tmp_path / "g.json"
    path.write_text("[0.01]", encoding="utf-8")
    with pytest.raises(ValueError, match="table"):
        load_gammas(path)


def test_sensitivity_rejects_bad_gammas():
    params = get_parameters("paper")
    with pytest.raises(ValueError, match="w"):
        sensitivity(params, C1, gammas={"w": -0.01})
    with pytest.raises(ValueError, match="foo"):
        sensitivity(params, C1, gammas={"foo": 0.01})
    with pytest.raises(ValueError, match="c1"):
        sensitivity(params, 1.0)
