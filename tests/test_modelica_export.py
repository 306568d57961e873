"""The exported Modelica plant: structure, parameters and derivatives through Modelica front ends.

rumoca compiles each exported file (balance, parameter units/descriptions/values) and pymoca's
CasADi backend evaluates its DAE (``tests/modelica_frontends.py``, in a subprocess): at 20
random states per mode the derivatives and the algebraics mu (pitch) and steer_torque, with
the pitch solved from the model's front-contact equation, must equal the plant FMU's
right-hand side (``Plant.rhs``, ``Plant.steer_torque``) to 1e-9 relative.  Corrupted copies (an
equation deleted, a sign changed) must fail the balance check or the comparison.  rumoca also
simulates each mode for 0.5 s; the trajectory must follow the Python plant's (DOP853).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from modelica_frontends import check_model, simulate_model
from scipy.integrate import solve_ivp

from cosim.cli import main
from fmu_plant.fmu import variables
from fmu_plant.fmu.modelica import STATES, export_modelica, model_text
from fmu_plant.fmu.plant import Inputs, Plant
from fmu_plant.model.params import FIELD_INFO, get_parameters
from fmu_plant.model.whipple import Bicycle
from fmukit.table import named

pytestmark = pytest.mark.slow

pytest.importorskip("rumoca", reason="rumoca compiles the exported Modelica model")
pytest.importorskip("pymoca", reason="pymoca evaluates the exported Modelica model")

RTOL = 1e-9
N_POINTS = 20
TABLE = named(variables.TABLE)
SET = {"servo": "paper", "torque": "benchmark"}  # parameter set of each mode's export
MSL_STUB = """package Modelica "The two connectors of the Modelica Standard Library the plant uses"
  package Blocks
    package Interfaces
      connector RealInput = input Real "'input Real' as connector";
      connector RealOutput = output Real "'output Real' as connector";
    end Interfaces;
  end Blocks;
end Modelica;
"""


def random_points(mode: str, n: int, seed: int = 5) -> list[dict]:
    """n states |theta| < 0.3 rad, |delta| < 0.5 rad, rates < 2 rad/s, phi_r_dot 5..15 rad/s.

    Mode 'servo': commands inside and beyond the steer travel and, at every fourth point, close
    to the steer angle (the rate limit not engaged); servo settings varied; the wheel lag on at
    odd points.  Mode 'torque': steer and drive torques.
    """
    rng = np.random.default_rng(seed)
    points = []
    for i in range(n):
        z = dict(zip(STATES, [rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.5),
                              rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(5, 15),
                              rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3)]))
        if mode == "servo":
            command = z["delta"] + rng.uniform(-0.02, 0.02) if i % 4 == 0 else rng.uniform(-2, 2)
            inputs = {"steer_command": command, "wheel_speed_command": rng.uniform(5, 15)}
            parameters = {"actuator_frequency": rng.uniform(20, 60),
                          "actuator_damping": rng.uniform(0.5, 1.2),
                          "steer_rate_limit": rng.uniform(0.5, 3.0),
                          "wheel_speed_time_constant": 0.15 if i % 2 else 0.0}
        else:
            inputs = {"steer_torque_input": rng.uniform(-5, 5), "drive_torque": rng.uniform(-5, 5)}
            parameters = {}
        points.append({"states": z, "inputs": inputs, "parameters": parameters})
    return points


def python_plant(mode: str, point: dict, defaults: dict[str, float]):
    """(z_dot, steer_torque, pitch) of the plant FMU's right-hand side at the point."""
    p = {**variables.defaults(), **defaults, **point["parameters"], "mode": mode}
    plant = Plant(p)
    z = [point["states"][n] for n in STATES]
    inputs = Inputs(**({name: 0.0 for name in Inputs._fields} | point["inputs"]))
    pitch = Bicycle(plant.bike.params, compiled=False).pitch(z[0], z[1])
    return np.array(plant.rhs(0.0, z, inputs)), plant.steer_torque(z, inputs), pitch


def worst_error(mode: str, points: list[dict], answer: dict) -> float:
    """Largest relative difference of der(x), mu and steer_torque from the Python plant."""
    defaults = {name: info["value"] for name, info in answer["parameters"].items()}
    worst = 0.0
    for point, result in zip(points, answer["points"], strict=True):
        z_dot, torque, pitch = python_plant(mode, point, defaults)
        model = np.array([result["der"][n] for n in STATES])
        got = np.append(model, [result["algebraics"]["steer_torque"],
                                result["algebraics"]["mu"]])
        want = np.append(z_dot, [torque, pitch])
        scale = np.maximum(np.abs(want), 1e-6)  # 1e-6: absolute floor for values near zero
        worst = max(worst, float(np.max(np.abs(got - want) / scale)))
    return worst


def export(tmp_path, mode: str, standalone: bool = True, name: str = "BicyclePlant"):
    out = tmp_path / f"{mode}{'' if standalone else '_msl'}" / f"{name}.mo"
    out.parent.mkdir(parents=True, exist_ok=True)
    return export_modelica(out, get_parameters(SET[mode]), mode, standalone)


@pytest.fixture(scope="module")
def checked(tmp_path_factory):
    """{mode: (points, answer)} for the standalone export of each mode (one child per mode)."""
    work = tmp_path_factory.mktemp("modelica")
    result = {}
    for mode in ("servo", "torque"):
        points = random_points(mode, N_POINTS)
        result[mode] = points, check_model(export(work, mode), points, work / mode)
    return result


@pytest.mark.parametrize("mode", ["servo", "torque"])
@pytest.mark.third_party_engine
def test_model_is_balanced(checked, mode):
    _, answer = checked[mode]
    s = answer["structure"]
    assert s["is_balanced"]
    assert s["n_equations"] == s["n_unknowns"] > 1000
    assert s["n_states"] == 8
    assert sorted(answer["states"]) == sorted(STATES)
    assert sorted(answer["inputs"]) == sorted(
        {"servo": ["steer_command", "wheel_speed_command"],
         "torque": ["drive_torque", "steer_torque_input"]}[mode])
    assert sorted(answer["outputs"]) == ["delta_measured", "steer_torque", "theta_measured"]


@pytest.mark.parametrize("mode", ["servo", "torque"])
@pytest.mark.third_party_engine
def test_derivatives_equal_the_python_plant(checked, mode):
    points, answer = checked[mode]
    assert len(answer["points"]) == N_POINTS
    assert max(r["residual"] for r in answer["points"]) < 1e-10
    assert worst_error(mode, points, answer) < RTOL


SIMULATIONS = {  # mode: (settings, inputs) of a 0.5 s run from a 0.02 rad lean
    "servo": ({"theta0": 0.02, "phi_r_dot0": 15.0}, {"steer_command": 0.1,
                                                     "wheel_speed_command": 12.0}),
    "torque": ({"theta0": 0.02, "phi_r_dot0": 18.0}, {"steer_torque_input": 0.3,
                                                      "drive_torque": 1.0}),
}


@pytest.mark.parametrize("mode", ["servo", "torque"])
@pytest.mark.third_party_engine
def test_simulation_in_rumoca_follows_the_python_plant(tmp_path, mode):
    """The model runs in a Modelica simulator: rumoca's BDF run (rtol 1e-10) against DOP853.

    Servo: the ideal wheel starts at wheel_speed_command (12 rad/s), not phi_r_dot0; the steer
    follows 0.1 rad at the rate limit while the bicycle falls to a lean of about 0.9 rad.
    """
    settings, inputs = SIMULATIONS[mode]
    bindings = ", ".join(f"{k} = {v!r}" for k, v in {**settings, **inputs}.items())
    wrapper = f"model Drive\n  BicyclePlant plant({bindings});\nend Drive;\n"
    run = simulate_model(export(tmp_path, mode), wrapper, [f"plant.{n}" for n in STATES],
                         tmp_path, stop=0.5, dt=0.01)
    values = {**variables.defaults(get_parameters(SET[mode])), **settings, "mode": mode}
    held = Inputs(**({name: 0.0 for name in Inputs._fields} | inputs))
    z0 = [settings.get(f"{n}0", 0.0) for n in STATES]
    if mode == "servo":
        z0[STATES.index("phi_r_dot")] = inputs["wheel_speed_command"]
    reference = solve_ivp(Plant(values).rhs, (0.0, 0.5), z0, method="DOP853",
                          rtol=1e-12, atol=1e-13, t_eval=run["time"], args=(held,))
    assert run["time"][-1] == pytest.approx(0.5) and len(run["time"]) == 51
    for i, name in enumerate(STATES):
        assert np.allclose(run[f"plant.{name}"], reference.y[i], rtol=0, atol=2e-8), name
    assert np.max(np.abs(reference.y[0])) > (0.5 if mode == "servo" else 0.05)


@pytest.mark.parametrize("mode", ["servo", "torque"])
@pytest.mark.third_party_engine
def test_parameters_have_units_descriptions_and_the_sets_defaults(checked, mode):
    parameters = checked[mode][1]["parameters"]
    values = get_parameters(SET[mode]).to_dict()
    for info in FIELD_INFO:
        p = parameters[info.key]
        assert p["unit"] == TABLE[info.key].unit
        assert p["description"] == info.doc
        assert p["value"] == pytest.approx(values[info.key], rel=1e-15)
    settings = [n for n in parameters if n not in values and not re.fullmatch(r"kt?\d+", n)]
    assert "gyro_drift" in settings and ("actuator_frequency" in settings) == (mode == "servo")
    for name in settings:
        assert parameters[name]["value"] == TABLE[name].start
        assert parameters[name]["unit"] == TABLE[name].unit
        assert parameters[name]["description"]


@pytest.mark.third_party_engine
def test_msl_connectors_give_the_same_model(tmp_path, checked):
    """Without --standalone the connectors are the Modelica Standard Library's (a stub here)."""
    library = tmp_path / "lib" / "Modelica"
    library.mkdir(parents=True)
    (library / "package.mo").write_text(MSL_STUB)
    model = export(tmp_path, "servo", standalone=False)
    text = model.read_text()
    assert "Modelica.Blocks.Interfaces.RealInput steer_command" in text
    assert "Modelica.Blocks.Interfaces.RealOutput theta(" in text
    answer = check_model(model, [], tmp_path, library=library.parent)
    assert answer["structure"] == checked["servo"][1]["structure"]


def delete_statement(text: str, name: str) -> str:
    """text without the equation ``name = ...;`` (which may span lines)."""
    corrupted, n = re.subn(rf"\n  {re.escape(name)} = [^;]*;", "", text)
    assert n == 1, f"no single equation for {name}"
    return corrupted


@pytest.mark.parametrize("deleted", ["der(psi)", "m11", "front_height"])
@pytest.mark.third_party_engine
def test_a_deleted_equation_fails_the_balance_check(tmp_path, deleted):
    model = export(tmp_path, "torque")
    if deleted == "front_height":  # the constraint itself, not the height's definition
        corrupted = model.read_text().replace("\n  front_height = 0;", "")
    else:
        corrupted = delete_statement(model.read_text(), deleted)
    assert corrupted != model.read_text()
    model.write_text(corrupted)
    answer = check_model(model, random_points("torque", 2), tmp_path)
    assert not answer["structure"]["is_balanced"]
    assert "unbalanced model" in answer["structure"]["error"]
    assert "points" not in answer


@pytest.mark.third_party_engine
def test_a_changed_equation_fails_the_comparison(tmp_path):
    """A sign error in one generated equation keeps the balance but not the derivatives."""
    model = export(tmp_path, "torque")
    text = model.read_text()
    corrupted, n = re.subn(r"\n  P1 = ", "\n  P1 = -", text)
    assert n == 1
    model.write_text(corrupted)
    points = random_points("torque", 3)
    answer = check_model(model, points, tmp_path)
    assert answer["structure"]["is_balanced"]
    assert worst_error("torque", points, answer) > 1e-3


@pytest.mark.parametrize("mode", ["servo", "torque"])
@pytest.mark.parametrize("standalone", [True, False])
def test_file_is_readable_and_self_contained(tmp_path, mode, standalone):
    text = export(tmp_path, mode, standalone).read_text()
    assert max(len(line) for line in text.splitlines()) <= 120
    assert ("Modelica." in text) != standalone
    assert text.startswith("model BicyclePlant ") and text.rstrip().endswith("end BicyclePlant;")
    assert re.search(r"annotation\(experiment\(StartTime = 0\.0, StopTime = 10\.0, "
                     r"Interval = 0\.01", text)
    for state in STATES:
        assert re.search(rf"^  der\({state}\) = |\*der\({state}\)", text, re.MULTILINE), state
    assert re.search(r"^  Real mu\(unit = \"rad\", start = [-0-9.e]+\)", text, re.MULTILINE)
    assert "\n  front_height = 0;" in text
    public, rest = text.split("\nprotected\n", 1)
    protected = rest.split("\nequation\n", 1)[0]
    assert re.search(r"^  (final parameter )?Real (e|kt?)\d+\b", public, re.MULTILINE) is None
    assert re.search(r"^  Real e\d+;$", protected, re.MULTILINE)
    assert re.search(r"^  final parameter Real kt?\d+ = ", protected, re.MULTILINE)


def test_bad_mode_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"mode = 'speed' is not allowed: must be one of "
                                         r"'servo', 'torque'"):
        export_modelica(tmp_path / "x.mo", get_parameters("paper"), "speed", True)
    assert not (tmp_path / "x.mo").exists()


def test_cli_writes_the_model(tmp_path, capsys):
    out = tmp_path / "BicyclePlant.mo"
    assert main(["export", "modelica", "--params", "benchmark", "--mode", "torque",
                 "--standalone", "-o", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    text = out.read_text()
    assert text == model_text(get_parameters("benchmark"), "torque", True)
    assert f'parameter Real w(unit = "m", min = 0.0) = {get_parameters("benchmark").w!r} ' in text
    # the plant FMU's bounds
    assert re.search(r'parameter Real lambda\(unit = "rad", min = -1\.5707963267948966, '
                     r'max = 1\.5707963267948966\) = ', text)
    assert main(["export", "modelica", "-o", str(out)]) == 0  # defaults: paper, servo, MSL
    assert out.read_text() == model_text(get_parameters("paper"), "servo", False)


@pytest.mark.parametrize("argv, message", [
    (["--mode", "speed"], (r"argument --mode: invalid choice: 'speed' \(choose from '?servo'?, "
                          r"'?torque'?\)")),  # quotes depend on the Python version
    (["--params", "nosuchset"], (r"bikefmu export: error: --params nosuchset: unknown parameter "
                                r"set 'nosuchset'")),
])
def test_cli_bad_arguments_exit_2(tmp_path, capsys, argv, message):
    out = tmp_path / "BicyclePlant.mo"
    try:
        status = main(["export", "modelica", *argv, "-o", str(out)])
    except SystemExit as exc:  # argparse's own errors
        status = exc.code
    assert status == 2
    assert re.search(message, capsys.readouterr().err)
    assert not out.exists()


def test_cli_unwritable_output_exits_2(tmp_path, capsys):
    out = tmp_path / "missing" / "BicyclePlant.mo"
    assert main(["export", "modelica", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("bikefmu export: error: ") and "cannot write" in err
    assert str(out) in err
