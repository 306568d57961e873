"""Tests of the real SteeringController FMU, built once per module and run with FMPy.

Input timing in ``fmpy.simulate_fmu`` (co-simulation, FMPy 0.3.x): before each
``doStep(t_n, h_n)`` the inputs are set to the signal interpolated at the step *start* ``t_n``
and held over the step; the outputs are recorded right after the step, at ``t_{n+1}``, *before*
the next input is applied.  With a direct-feedthrough output the row at ``t_{n+1}`` is therefore
``clip(c1*theta(t_n) + c0~(t_{n+1}))``; the row at ``t_0`` is read after initialization with the
input at ``t_0``.  The reference below reproduces exactly that (and FMPy's communication points
``t_n = start + n*dt``).
"""

from __future__ import annotations

import functools
import math
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Discard, fmi2Error
from fmpy.validation import validate_fmu
from fmu_instance import fmi_start_values

from fmu_controller.build import build_controller_fmu
from fmu_controller.laws import LAWS, ControlLaw, advance_intercept, steer_command
from fmu_controller.variables import LAW

MODIFIED = {"law": "modified", "c1": -2.0, "c0": 0.05, "omega0": 12.0, "eps": 0.3,
            "delta1": 0.05, "delta_star": 0.02, "steer_limit": 0.12}


@pytest.fixture(scope="module")
def fmu_path(tmp_path_factory) -> Path:
    return build_controller_fmu(tmp_path_factory.mktemp("controller_fmu"))


@pytest.fixture(scope="module")
def md(fmu_path):
    return read_model_description(str(fmu_path))


@pytest.fixture(scope="module")
def vr(md):
    return {v.name: v.valueReference for v in md.modelVariables}


@pytest.fixture
def make(fmu_instance, fmu_path):
    """factory(name=..., unzipdir=...) -> an instance of the controller FMU."""
    return functools.partial(fmu_instance, fmu_path, name="ctl")


def theta_signal(t):
    return 0.05 * np.sin(2.0 * t) + 0.02 * np.cos(5.0 * t) - 0.01


# --- static checks -------------------------------------------------------------------------

def test_validate_fmu(fmu_path):
    assert validate_fmu(str(fmu_path)) == []


def test_interface(md):
    by_name = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables if v.causality == "input"] == [
        "theta_measured", "delta_measured"]
    assert [v.name for v in md.modelVariables if v.causality == "output"] == [
        "steer_command", "wheel_speed_command", "intercept"]
    assert {v.name for v in md.modelVariables if v.causality == "parameter"} == {
        "law", "c1", "c0", "omega0", "eps", "delta1", "delta_star", "steer_limit"}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in {"rad", "rad/s", "rad/rad"}, v.name
        if v.causality == "output":  # computed from the parameters and inputs
            assert v.initial == "calculated" and v.start is None
        if v.causality == "parameter":  # law and the initial intercept are fixed
            assert v.variability == ("fixed" if v.name in ("law", "c0") else "tunable"), v.name
    assert by_name["law"].type == "Enumeration"
    assert by_name["law"].start == str(LAWS.index(ControlLaw().law) + 1)  # modified: 2
    assert [(i.name, i.value) for i in by_name["law"].declaredType.items] == [
        ("linear", "1"), ("modified", "2")]
    assert by_name["wheel_speed_command"].unit == "rad/s"
    assert by_name["omega0"].unit == "rad/s" and by_name["eps"].unit == "rad/s"
    assert by_name["c1"].unit == "rad/rad"
    # start values agree with the Python defaults
    defaults = ControlLaw()
    for name, value in defaults.as_dict().items():
        if name != "law":
            assert float(by_name[name].start) == value, name
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert float(md.defaultExperiment.startTime) == 0.0
    assert float(md.defaultExperiment.stopTime) == 10.0
    assert float(md.defaultExperiment.stepSize) == 0.01


def test_output_dependencies(md):
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert deps == {"steer_command": ["theta_measured"], "wheel_speed_command": [],
                    "intercept": []}


def test_fmu_contents(fmu_path):
    with zipfile.ZipFile(fmu_path) as zf:
        names = set(zf.namelist())
        assert "resources/bikefmu_steering_controller.py" in names
        assert "resources/bikefmu_controller_model/laws.py" in names
        assert zf.read("resources/requirements.txt").decode().split() == ["numpy"]
        assert zf.read("resources/slavemodule.txt").decode() == "bikefmu_steering_controller"
        laws_src = (Path(__file__).parents[1] / "fmu_controller" / "laws.py").read_text()
        bundled = zf.read("resources/bikefmu_controller_model/laws.py").decode()
        # the source, but for its import of the FMU support, which names the bundled copy
        assert bundled == laws_src.replace("from fmukit.table import",
                                           "from bikefmu_controller_fmi.table import")


def test_reproducible_build(fmu_path, tmp_path):
    again = build_controller_fmu(tmp_path / "again")
    with zipfile.ZipFile(fmu_path) as a, zipfile.ZipFile(again) as b:
        xml_a, xml_b = a.read("modelDescription.xml"), b.read("modelDescription.xml")
    assert xml_a == xml_b
    assert b'generationDateAndTime="2026-12-22T00:00:00Z"' in xml_a  # fmukit.release.DATE
    assert fmu_path.read_bytes() == again.read_bytes()  # the whole archive, too


def test_build_leaves_no_import_side_effects(tmp_path):
    before, modules_before = list(sys.path), set(sys.modules)
    build_controller_fmu(tmp_path)
    assert sys.path == before
    # the FMU's own modules, imported by the builder, are not left loaded (whatever ran before)
    assert not {m for m in set(sys.modules) - modules_before if m.startswith("bikefmu_")}


# --- simulate_fmu against the Python law -------------------------------------------------

def reference(params, t_grid, theta):
    """Outputs recorded by FMPy at t_grid when theta[n] is applied over [t_grid[n], t_grid[n+1]]."""
    law = ControlLaw(**params)
    c0 = law.c0
    steer = [steer_command(law, theta[0], c0)]
    intercept = [c0]
    for n in range(len(t_grid) - 1):
        c0 = advance_intercept(law, c0, theta[n], t_grid[n + 1] - t_grid[n])
        steer.append(steer_command(law, theta[n], c0))  # input still theta[n] when recorded
        intercept.append(c0)
    return np.array(steer), np.array(intercept)


@pytest.mark.parametrize("params", [MODIFIED, dict(MODIFIED, law="linear"),
                                    dict(MODIFIED, steer_limit=math.inf, eps=2.0)])
def test_simulate_fmu_matches_law(fmu_path, params):
    dt, stop = 0.01, 3.0
    n = round(stop / dt)
    t_grid = 0.0 + np.arange(n + 1) * dt  # FMPy's communication points start + k*dt
    theta = theta_signal(t_grid)
    signal = np.array(list(zip(t_grid, theta, np.zeros_like(theta))),
                      dtype=[("time", np.float64), ("theta_measured", np.float64),
                             ("delta_measured", np.float64)])
    result = simulate_fmu(str(fmu_path), fmi_type="CoSimulation", start_time=0.0,
                          stop_time=stop, output_interval=dt, input=signal,
                          start_values=fmi_start_values(fmu_path, params),
                          output=["steer_command", "intercept", "wheel_speed_command"])
    np.testing.assert_array_equal(result["time"], t_grid)
    steer_ref, intercept_ref = reference(params, t_grid, theta)
    np.testing.assert_allclose(result["intercept"], intercept_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result["steer_command"], steer_ref, rtol=0, atol=1e-9)
    assert np.all(result["wheel_speed_command"] == params["omega0"])
    if params["law"] == "linear":
        assert np.all(result["intercept"] == params["c0"])
    else:
        assert np.ptp(result["intercept"]) > 0.01  # the intercept really moves
    if params["steer_limit"] < math.inf:
        assert np.max(np.abs(result["steer_command"])) == params["steer_limit"]  # clip active


def test_simulate_fmu_modified_visits_all_branches():
    """The reference trajectory of the modified case covers |u| < 1 and saturation."""
    law = ControlLaw(**MODIFIED)
    t_grid = np.arange(301) * 0.01
    theta = theta_signal(t_grid)
    _, c0 = reference(MODIFIED, t_grid, theta)
    u = (law.c1 * theta + c0 - law.delta_star) / law.delta1
    assert np.any(np.abs(u) < 1) and np.any(np.abs(u) > 1)


# --- low-level FMU2Slave -------------------------------------------------------------------

def test_feedthrough_without_dostep(make):
    inst = make().init(MODIFIED, {"theta_measured": 0.0})
    law = ControlLaw(**MODIFIED)
    assert inst.get("steer_command", "intercept") == [law.c0, law.c0]
    for theta in (0.01, -0.02, 0.5):
        inst.set(theta_measured=theta)
        steer, intercept = inst.get("steer_command", "intercept")
        assert steer == steer_command(law, theta, law.c0)
        assert intercept == law.c0
    inst.step(0.0, 0.1)
    c0 = advance_intercept(law, law.c0, 0.5, 0.1)
    assert inst.get("intercept") == [c0]
    inst.set(theta_measured=0.0)
    assert inst.get("steer_command") == [steer_command(law, 0.0, c0)]
    assert inst.get("wheel_speed_command") == [MODIFIED["omega0"]]


def test_outputs_during_initialization(make):
    inst = make()
    f = inst.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setReal([inst.vr["c0"], inst.vr["c1"]], [0.07, -3.0])
    inst.set(theta_measured=0.01)
    assert inst.get("intercept") == [0.07]
    assert inst.get("steer_command") == pytest.approx([0.04], abs=1e-15)
    f.exitInitializationMode()


def run(inst, t0, thetas, h):
    """Step with the given inputs; return the outputs after every step."""
    out = []
    t = t0
    for theta in thetas:
        inst.set(theta_measured=theta)
        inst.step(t, h)
        t += h
        out.append(inst.get("steer_command", "intercept", "wheel_speed_command"))
    return out, t


def test_get_set_fmu_state(make):
    inst = make().init(MODIFIED)
    h = 0.01
    _, t1 = run(inst, 0.0, theta_signal(np.arange(50) * h), h)
    state = inst.fmu.getFMUstate()
    thetas = theta_signal(t1 + np.arange(80) * h)
    first, t2 = run(inst, t1, thetas, h)
    inst.fmu.setFMUstate(state)
    assert inst.get("intercept") != first[-1][1:2]
    second, t2b = run(inst, t1, thetas, h)
    assert second == first and t2b == t2
    inst.fmu.freeFMUstate(state)


def test_serialized_state_into_fresh_instance(make):
    a = make(name="a").init(MODIFIED)
    h = 0.01
    _, t1 = run(a, 0.0, theta_signal(np.arange(40) * h), h)
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    a.fmu.freeFMUstate(state)
    assert b'"c0_tilde"' in blob and b'"time"' in blob
    thetas = theta_signal(t1 + np.arange(60) * h)
    expected, _ = run(a, t1, thetas, h)

    b = make(name="b")  # fresh: instantiated only, default parameters
    restored = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(restored)
    b.fmu.freeFMUstate(restored)
    got, _ = run(b, t1, thetas, h)
    assert got == expected


@pytest.mark.parametrize(
    "params, field",
    [
        ({"eps": -0.5}, "eps"),
        ({"law": "modified", "eps": 0.0}, "eps"),
        ({"omega0": 0.0}, "omega0"),
        ({"delta1": -1.0}, "delta1"),
        ({"steer_limit": 0.0}, "steer_limit"),
        ({"c1": math.nan}, "c1"),
        ({"law": 3}, "law"),  # no item of the Enumeration Law has the value 3
    ],
)
def test_bad_parameter_fails_initialization(make, params, field):
    inst = make()
    with pytest.raises(FMICallException) as info:
        inst.init(params)
    assert info.value.status == fmi2Error  # the instance stays usable
    text = " ".join(m for _, m in inst.messages)
    value = params[field]
    assert f"{field} = {value!r}" in text and "allowed" in text


FATAL_SCRIPT = r"""
import gc, sys
from fmpy import extract, instantiate_fmu, read_model_description
from fmpy.fmi1 import FMICallException

fmu, status = sys.argv[1], int(sys.argv[2])  # the status of the failed initialization
md = read_model_description(fmu)
vr = {v.name: v.valueReference for v in md.modelVariables}
unzipdir = extract(fmu)

ok = instantiate_fmu(unzipdir, md, fmi_type="CoSimulation")
ok.setupExperiment(startTime=0.0)
ok.enterInitializationMode()
ok.setReal([vr["omega0"]], [10.0])
ok.exitInitializationMode()
ok.doStep(0.0, 0.1)
cls = sys.modules["bikefmu_steering_controller"].SteeringController
gc.collect()
before = sys.getrefcount(cls)
for _ in range(5):
    f = instantiate_fmu(unzipdir, md, fmi_type="CoSimulation", debug_logging=True,
                        logger=lambda *args: None)
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setReal([vr["omega0"]], [-1.0])
    try:
        f.exitInitializationMode()
    except FMICallException as exc:
        assert exc.status == status, exc.status
    else:
        raise AssertionError("initialization did not fail")
    if status == 3:  # fmi2Error: the instance stays in initialization mode
        f.setReal([vr["omega0"]], [5.0])
        f.exitInitializationMode()
        f.doStep(0.0, 0.1)
    f.freeInstance()
    gc.collect()
gc.collect()
after = sys.getrefcount(cls)
assert ok.getReal([vr["wheel_speed_command"]]) == [10.0]
ok.doStep(0.1, 0.1)
ok.terminate()
ok.freeInstance()
gc.collect()
print("refcounts", before, after)
"""


def test_failed_initialization_leaves_python_intact(fmu_path, tmp_path):
    """A failed initialization is fmi2Error and leaves the instance and the interpreter intact:
    the FMU's export library keeps the slave's references until fmi2FreeInstance (pythonfmu's
    own released them twice), and nothing leaks (the class's reference count is back where it
    was).  Run in a child process: a double release crashes it at a later garbage
    collection."""
    _fatal_script(fmu_path, 3, tmp_path)


def _fatal_script(fmu: Path, status: int, work: Path) -> None:
    """FATAL_SCRIPT on ``fmu`` in a child process: initialization fails with ``status``, the
    other instance is intact and the class's reference count is back where it was."""
    import subprocess

    proc = subprocess.run([sys.executable, "-c", FATAL_SCRIPT, str(fmu), str(status)],
                          capture_output=True, text=True, timeout=120, cwd=work, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    counts = proc.stdout.split("refcounts")[-1].split()
    assert counts[0] == counts[1]


def test_without_a_compiler_pythonfmus_library_and_its_workaround(tmp_path, monkeypatch):
    """No C++ compiler: the FMU keeps pythonfmu's library (with a warning: not for native
    hosts), says so in its marker, and the slave balances that library's double release
    after a Python exception (fmi2Fatal), so that Python stays intact."""
    import pythonfmu

    from fmukit.export_library import ExportLibraryWarning

    monkeypatch.setenv("CXX", str(tmp_path / "no-compiler"))
    with pytest.warns(ExportLibraryWarning, match="crashes native FMI hosts at exit"):
        fmu = build_controller_fmu(tmp_path / "stock")
    stock = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64"
    with zipfile.ZipFile(fmu) as zf:
        assert zf.read("binaries/linux64/SteeringController.so") == \
            (stock / "libpythonfmu-export.so").read_bytes()
        marker = zf.read("resources/bikefmu_controller_fmi/export_library.txt").decode()
    assert marker.splitlines() == [f"linux64 pythonfmu {pythonfmu.__version__}",
                                   f"win64 pythonfmu {pythonfmu.__version__}"]
    _fatal_script(fmu, 4, tmp_path)


def test_setting_an_output_is_refused(make):
    inst = make().init(MODIFIED)
    with pytest.raises(FMICallException) as info:
        inst.set(intercept=1.0)
    assert info.value.status == fmi2Error
    assert inst.get("intercept") == [MODIFIED["c0"]]
    assert any("intercept cannot be set" in m for _, m in inst.messages)


def test_bad_parameter_fails_simulate_fmu(fmu_path):
    with pytest.raises(FMICallException):
        simulate_fmu(str(fmu_path), start_values={"law": LAW.value("modified"), "eps": 0.0},
                     stop_time=0.1)


@pytest.mark.parametrize("name, bad", [("theta_measured", math.nan),
                                       ("theta_measured", math.inf),
                                       ("delta_measured", -math.inf)])
def test_non_finite_input_refused_state_unchanged(make, name, bad):
    inst = make().init(MODIFIED)
    law = ControlLaw(**MODIFIED)
    h = 0.05
    inst.set(theta_measured=0.01)
    inst.step(0.0, h)
    c0 = advance_intercept(law, law.c0, 0.01, h)
    inst.set(**{name: bad})
    with pytest.raises(FMICallException) as info:
        inst.step(h, h)
    assert info.value.status == fmi2Discard
    assert any(name in m and "not finite" in m for _, m in inst.messages)
    assert inst.get("intercept") == [c0]
    # a valid step from the same point continues from the unchanged state
    inst.set(theta_measured=-0.02, delta_measured=0.0)
    inst.step(h, h)
    assert inst.get("intercept") == [advance_intercept(law, c0, -0.02, h)]


@pytest.mark.parametrize("h", [0.0, -0.01, math.nan, math.inf])
def test_non_positive_step_refused(make, h):
    inst = make().init(MODIFIED, {"theta_measured": 0.01})
    before = inst.get("intercept")
    with pytest.raises(FMICallException) as info:
        inst.step(0.0, h)
    assert info.value.status == fmi2Discard
    assert any("step size" in m for _, m in inst.messages)
    assert inst.get("intercept") == before
    inst.step(0.0, 0.01)
    assert inst.get("intercept") != before


def test_fixed_parameter_not_changed_after_initialization(make):
    inst = make().init(MODIFIED)
    with pytest.raises(FMICallException) as info:
        inst.fmu.setReal([inst.vr["c0"]], [5.0])
    assert info.value.status == fmi2Error
    assert inst.get("c0") == [MODIFIED["c0"]]
    assert any("c0 is fixed" in m for _, m in inst.messages)


def test_law_imported_from_the_packaged_copy(make):
    inst = make().init(MODIFIED)
    module = sys.modules["bikefmu_controller_model.laws"]
    assert Path(module.__file__).parts[-2:] == ("bikefmu_controller_model", "laws.py")
    slave = sys.modules["bikefmu_steering_controller"]
    assert slave._laws is module
    assert inst.get("wheel_speed_command") == [MODIFIED["omega0"]]


def test_two_instances_from_two_unzip_dirs(fmu_path, md, vr, make):
    a = make(unzipdir=extract(str(fmu_path)), name="a").init(MODIFIED)
    params_b = dict(MODIFIED, c1=-1.0, c0=-0.03, eps=0.1)
    b = make(unzipdir=extract(str(fmu_path)), name="b").init(params_b)
    assert a.unzipdir != b.unzipdir
    law_a, law_b = ControlLaw(**MODIFIED), ControlLaw(**params_b)
    c0a, c0b = law_a.c0, law_b.c0
    h = 0.02
    for k in range(100):
        ta, tb = 0.03 * math.sin(0.1 * k), -0.02 * math.cos(0.07 * k)
        a.set(theta_measured=ta)
        b.set(theta_measured=tb)
        a.step(k * h, h)
        b.step(k * h, h)
        c0a = advance_intercept(law_a, c0a, ta, h)
        c0b = advance_intercept(law_b, c0b, tb, h)
        assert a.get("steer_command", "intercept") == [steer_command(law_a, ta, c0a), c0a]
        assert b.get("steer_command", "intercept") == [steer_command(law_b, tb, c0b), c0b]
