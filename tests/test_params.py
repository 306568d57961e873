"""Tests of fmu_plant.model.params: benchmark conversion, validation, files and set lookup."""

import dataclasses
import math

import numpy as np
import pytest

from fmu_plant.model.params import (
    BUILTIN_SETS,
    FIELD_INFO,
    BicycleParameters,
    ParameterError,
    benchmark,
    from_meijaard,
    get_parameters,
    head_inertia_ground_axes,
    load,
    paper,
    save,
)


@pytest.fixture(scope="module")
def published(meijaard_reference) -> dict[str, float]:
    return meijaard_reference["parameters"]


def _with(**changes: float) -> BicycleParameters:
    return dataclasses.replace(paper(), **changes)


# --- benchmark conversion -----------------------------------------------------------------


def test_benchmark_round_trips_to_published_z_down_values(published):
    b = benchmark()
    h = head_inertia_ground_axes(b)
    back = {
        "w": b.w, "c": b.c, "lambda": b.lambda_, "g": b.g,
        "rR": b.R_r, "mR": b.m_r, "IRxx": b.I_r_xx, "IRyy": b.I_r_yy,
        "xB": b.x_s, "zB": -b.z_s, "mB": b.m_s,
        "IBxx": b.I_s_xx, "IByy": b.I_s_yy, "IBzz": b.I_s_zz, "IBxz": -b.I_s_xz,
        "xH": b.x_h, "zH": -b.z_h, "mH": b.m_h,
        "IHxx": h[0, 0], "IHyy": h[1, 1], "IHzz": h[2, 2], "IHxz": -h[0, 2],
        "rF": b.R_f, "mF": b.m_f, "IFxx": b.I_f_xx, "IFyy": b.I_f_yy,
    }  # fmt: skip
    assert set(back) == set(published)
    for key, value in published.items():
        assert back[key] == pytest.approx(value, rel=1e-13, abs=1e-16), key


def test_benchmark_equals_conversion_of_published_table(published):
    converted = from_meijaard(published)
    for key, value in benchmark().to_dict().items():
        assert converted.to_dict()[key] == pytest.approx(value, rel=1e-14, abs=1e-17), key


def test_benchmark_z_up_signs():
    b = benchmark()
    assert (b.z_s, b.z_h) == (0.9, 0.7)
    assert b.I_s_xz == -2.4
    assert head_inertia_ground_axes(b)[0, 2] == pytest.approx(0.00756, rel=1e-12)
    assert b.lambda_ == math.pi / 10


def test_benchmark_head_inertia_in_head_axes_matches_closed_form():
    lam = math.pi / 10
    cl, sl = math.cos(lam), math.sin(lam)
    ixx, izz, ixz = 0.05892, 0.00708, 0.00756  # z-up, ground-parallel axes
    b = benchmark()
    assert b.I_h_xx == pytest.approx(cl**2 * ixx + 2 * sl * cl * ixz + sl**2 * izz, rel=1e-14)
    assert b.I_h_zz == pytest.approx(sl**2 * ixx - 2 * sl * cl * ixz + cl**2 * izz, rel=1e-14)
    assert b.I_h_xz == pytest.approx(
        -sl * cl * ixx + (cl**2 - sl**2) * ixz + sl * cl * izz, rel=1e-14
    )
    assert b.I_h_yy == 0.06
    # Hand-computed values, 9 significant digits.
    assert b.I_h_xx == pytest.approx(0.0584133770, rel=1e-9)
    assert b.I_h_zz == pytest.approx(0.00758662300, rel=1e-9)
    assert b.I_h_xz == pytest.approx(-0.00911922526, rel=1e-9)


def test_head_inertia_ground_axes_preserves_invariants():
    p = paper()
    h = head_inertia_ground_axes(p)
    head = np.array([[p.I_h_xx, 0, p.I_h_xz], [0, p.I_h_yy, 0], [p.I_h_xz, 0, p.I_h_zz]])
    np.testing.assert_allclose(h, h.T, atol=1e-18)
    assert h[0, 1] == h[1, 0] == h[1, 2] == h[2, 1] == 0.0
    np.testing.assert_allclose(np.linalg.eigvalsh(h), np.linalg.eigvalsh(head), rtol=1e-13)
    # With lambda = 0 the head axes are the ground-parallel axes.
    np.testing.assert_allclose(head_inertia_ground_axes(_with(lambda_=0.0)), head, rtol=1e-15)


# --- built-in sets --------------------------------------------------------------------------


def test_paper_values():
    p = paper()
    assert (p.w, p.c, p.lambda_, p.g) == (0.935, 0.046, 0.175, 9.81)
    assert (p.m_s, p.I_s_xz, p.m_h, p.I_h_xz) == (13.2490, -0.1215, 2.8315, 0.0157)
    assert (
        (p.R_r, p.m_r, p.I_r_xx, p.I_r_yy)
        == (p.R_f, p.m_f, p.I_f_xx, p.I_f_yy)
        == (0.26, 1.0865, 0.0293, 0.0584)
    )


def test_field_order_and_keys():
    assert [info.key for info in FIELD_INFO] == [
        "w", "c", "lambda", "R_r", "m_r", "I_r_xx", "I_r_yy",
        "x_s", "z_s", "m_s", "I_s_xx", "I_s_yy", "I_s_zz", "I_s_xz",
        "x_h", "z_h", "m_h", "I_h_xx", "I_h_yy", "I_h_zz", "I_h_xz",
        "R_f", "m_f", "I_f_xx", "I_f_yy", "g",
    ]  # fmt: skip
    assert list(paper().to_dict()) == [info.key for info in FIELD_INFO]
    assert all(info.unit for info in FIELD_INFO)


def test_builtin_sets():
    assert set(BUILTIN_SETS) == {"paper", "benchmark"}
    assert BUILTIN_SETS["paper"]() == paper()
    assert BUILTIN_SETS["benchmark"]() == benchmark()


# --- validation -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("m_s", math.nan, r"^m_s = nan kg is out of range: must be finite$"),
        ("c", math.inf, r"^c = inf m is out of range: must be finite$"),
        ("x_h", -math.inf, r"^x_h = -inf m is out of range: must be finite$"),
        ("I_h_xz", math.nan, r"^I_h_xz = nan kg m\^2 is out of range: must be finite$"),
        ("m_s", -1.0, r"^m_s = -1\.0 kg is out of range: must be > 0$"),
        ("m_r", 0.0, r"^m_r = 0\.0 kg is out of range: must be > 0$"),
        ("m_h", -2.0, r"^m_h = -2\.0 kg is out of range: must be > 0$"),
        ("m_f", 0.0, r"^m_f = 0\.0 kg is out of range: must be > 0$"),
        ("w", 0.0, r"^w = 0\.0 m is out of range: must be > 0$"),
        ("R_r", -0.26, r"^R_r = -0\.26 m is out of range: must be > 0$"),
        ("R_f", 0.0, r"^R_f = 0\.0 m is out of range: must be > 0$"),
        ("g", 0.0, r"^g = 0\.0 m/s\^2 is out of range: must be > 0$"),
        ("I_r_xx", 0.0, r"^I_r_xx = 0\.0 kg m\^2 is out of range: must be > 0$"),
        ("I_f_yy", -0.01, r"^I_f_yy = -0\.01 kg m\^2 is out of range: must be > 0$"),
        ("I_s_xx", 0.0, r"^I_s_xx = 0\.0 kg m\^2 is out of range: must be > 0$"),
        ("I_s_zz", -0.3, r"^I_s_zz = -0\.3 kg m\^2 is out of range: must be > 0$"),
        ("I_h_yy", 0.0, r"^I_h_yy = 0\.0 kg m\^2 is out of range: must be > 0$"),
        ("I_h_zz", -0.01, r"^I_h_zz = -0\.01 kg m\^2 is out of range: must be > 0$"),
        ("lambda_", 1.6, r"^lambda = 1\.6 rad is out of range: must satisfy \|lambda\| < pi/2"),
        ("lambda_", -1.6, r"^lambda = -1\.6 rad is out of range"),
        ("lambda_", math.pi / 2, r"^lambda = 1\.5707963267948966 rad is out of range"),
        ("z_s", 0.0, r"^z_s = 0\.0 m is out of range: must be > 0 \(mass centre above the ground\)$"),
        ("z_h", -0.5, r"^z_h = -0\.5 m is out of range: must be > 0 \(mass centre above the ground\)$"),
        # sqrt(0.2513 * 0.3320) = 0.288845
        ("I_s_xz", 0.3, r"^I_s_xz = 0\.3 kg m\^2 is out of range: .*< sqrt\(I_s_xx\*I_s_zz\) = 0\.288845 \(positive definite\)$"),
        # sqrt(0.0365 * 0.0132) = 0.0219499
        ("I_h_xz", -0.03, r"^I_h_xz = -0\.03 kg m\^2 is out of range: .*= 0\.0219499 \(positive definite\)$"),
        # 0.2513 + 0.3320 = 0.5833
        ("I_s_yy", 0.6, r"^I_s_yy = 0\.6 kg m\^2 is out of range: must be <= I_s_xx \+ I_s_zz = 0\.5833 \(triangle"),
        ("I_h_yy", 0.05, r"^I_h_yy = 0\.05 kg m\^2 is out of range: must be <= I_h_xx \+ I_h_zz = 0\.0497 \(triangle"),
        # |0.2513 - 0.3320| = 0.0807
        ("I_s_yy", 0.05, r"^I_s_yy = 0\.05 kg m\^2 is out of range: must be >= \|I_s_xx - I_s_zz\| = 0\.0807 \(triangle"),
        # 0.5 * sqrt(0.5147^2 - 0.0807^2) = 0.254167
        ("I_s_xz", -0.27, r"^I_s_xz = -0\.27 kg m\^2 is out of range: must satisfy \|I_s_xz\| <= 0\.254167 \(triangle"),
        # 0.5 * sqrt(0.0445^2 - 0.0233^2) = 0.0189563
        ("I_h_xz", 0.02, r"^I_h_xz = 0\.02 kg m\^2 is out of range: must satisfy \|I_h_xz\| <= 0\.0189563 \(triangle"),
        # 2 * 0.0293 = 0.0586
        ("I_r_yy", 0.06, r"^I_r_yy = 0\.06 kg m\^2 is out of range: must be <= 2\*I_r_xx = 0\.0586 \(triangle"),
        ("I_f_yy", 0.1, r"^I_f_yy = 0\.1 kg m\^2 is out of range: must be <= 2\*I_f_xx = 0\.0586 \(triangle"),
    ],
)  # fmt: skip
def test_validation_names_field_value_and_range(field, value, match):
    with pytest.raises(ParameterError, match=match) as info:
        _with(**{field: value})
    assert "\n" not in str(info.value)


def test_parameter_error_is_value_error():
    assert issubclass(ParameterError, ValueError)
    with pytest.raises(ValueError, match="m_s"):
        _with(m_s=-1.0)


@pytest.mark.parametrize("value", ["abc", True, None, [1.0]])
def test_non_numbers_are_rejected(value):
    with pytest.raises(ParameterError, match=r"^m_s = .* is not a real number$"):
        _with(m_s=value)


def test_accepted_edge_cases():
    assert _with(c=-0.05).c == -0.05  # negative trail is allowed
    assert _with(lambda_=-0.2).lambda_ == -0.2
    assert _with(x_s=-0.1, x_h=1.2).x_s == -0.1
    # Triangle inequality with equality: thin disc wheel, planar saddle.
    assert _with(I_r_yy=2 * 0.0293).I_r_yy == 0.0586
    assert _with(I_s_yy=0.2513 + 0.3320).I_s_yy == pytest.approx(0.5833)
    m = _with(m_s=13)
    assert isinstance(m.m_s, float) and m.m_s == 13.0


def test_validate_is_rerunnable_and_frozen():
    p = paper()
    p.validate()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.m_s = 1.0  # type: ignore[misc]


# --- dict and files -------------------------------------------------------------------------


def test_dict_round_trip_and_default_g():
    d = benchmark().to_dict()
    assert "lambda" in d and "lambda_" not in d
    assert BicycleParameters.from_dict(d) == benchmark()
    del d["g"]
    assert BicycleParameters.from_dict(d).g == 9.81


def test_unknown_keys_are_named():
    d = paper().to_dict() | {"lambda_": 0.1, "mass": 3.0}
    with pytest.raises(ParameterError, match=r"^unknown parameter key\(s\): lambda_, mass$"):
        BicycleParameters.from_dict(d)


def test_missing_keys_are_named():
    d = paper().to_dict()
    del d["w"], d["lambda"], d["I_h_xz"]
    with pytest.raises(ParameterError, match=r"^missing parameter key\(s\): w, lambda, I_h_xz$"):
        BicycleParameters.from_dict(d)


def test_from_dict_rejects_non_mapping():
    with pytest.raises(ParameterError, match="table of key = number, got list"):
        BicycleParameters.from_dict([1.0, 2.0])  # type: ignore[arg-type]


@pytest.mark.parametrize("suffix", [".toml", ".json"])
@pytest.mark.parametrize("make", [paper, benchmark])
def test_file_round_trip(tmp_path, suffix, make):
    path = tmp_path / f"set{suffix}"
    save(make(), path)
    assert load(path) == make()
    assert load(str(path)).to_dict() == make().to_dict()


def test_toml_file_uses_file_keys(tmp_path):
    path = tmp_path / "p.toml"
    save(paper(), path)
    text = path.read_text(encoding="utf-8")
    assert "lambda = 0.175\n" in text and "lambda_" not in text


def test_load_reports_bad_files(tmp_path):
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("w = = 1\n", encoding="utf-8")
    with pytest.raises(ParameterError, match="^invalid TOML: "):
        load(bad_toml)
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("{", encoding="utf-8")
    with pytest.raises(ParameterError, match="^invalid JSON: "):
        load(bad_json)
    other = tmp_path / "p.yaml"
    other.write_text("w: 1\n", encoding="utf-8")
    with pytest.raises(ParameterError, match=r"unsupported parameter file type '\.yaml'"):
        load(other)
    with pytest.raises(ParameterError, match=r"unsupported parameter file type '\.txt'"):
        save(paper(), tmp_path / "p.txt")
    with pytest.raises(FileNotFoundError):
        load(tmp_path / "absent.toml")
    for suffix in (".toml", ".json"):
        latin1 = tmp_path / f"latin1{suffix}"
        latin1.write_bytes(b'{"w": "\xe9"}' if suffix == ".json" else b"w = '\xe9'\n")
        with pytest.raises(ParameterError, match=r"^not UTF-8 text \(byte \d+"):
            load(latin1)


def test_integers_too_large_for_a_float_are_named(tmp_path):
    values = paper().to_dict() | {"m_s": 10**400}
    with pytest.raises(ParameterError, match="^m_s = an integer of 401 digits is out of range"):
        BicycleParameters.from_dict(values)


def test_load_validates_and_names_keys(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(
        "\n".join(f"{k} = {v!r}" for k, v in (paper().to_dict() | {"m_h": -2.0}).items())
    )
    with pytest.raises(ParameterError, match=r"^m_h = -2\.0 kg is out of range"):
        load(path)
    path.write_text("w = 1.0\nfoo = 2.0\n")
    with pytest.raises(ParameterError, match=r"unknown parameter key\(s\): foo"):
        load(path)


# --- get_parameters -------------------------------------------------------------------------


def test_get_parameters(tmp_path):
    assert get_parameters() == paper()
    assert get_parameters("paper") == paper()
    assert get_parameters("benchmark") == benchmark()
    custom = _with(m_s=20.0)
    path = tmp_path / "custom.json"
    save(custom, path)
    assert get_parameters(path) == custom
    assert get_parameters(str(path)).m_s == 20.0


def test_get_parameters_errors(tmp_path):
    with pytest.raises(
        ParameterError, match=r"^unknown parameter set 'papr': expected 'paper', 'benchmark' or"
    ):
        get_parameters("papr")
    with pytest.raises(ParameterError, match=r"^parameter file not found: .*absent\.toml$"):
        get_parameters(tmp_path / "absent.toml")
