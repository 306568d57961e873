"""SSP and OSP export (cosim.export.ssp, cosim.export.osp, bikefmu export): structure, schema,
warnings, CLI."""

import io
import warnings
import zipfile
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from xml.etree import ElementTree as ET

import fmpy
import pytest
from fmpy import read_model_description
from lxml import etree

from cosim import load_scenario, resolve_scenario
from cosim.cli import main
from cosim.export.osp import FILE_NAME as OSP_FILE
from cosim.export.osp import NAMESPACE as OSP_NS
from cosim.export.osp import write_osp
from cosim.export.ssp import (
    DELAY_ANNOTATION,
    NS,
    PARAMETER_SET,
    SSD_NAME,
    ExportWarning,
    exported_start,
    system_structure,
    value_text,
    write_ssp,
)

SCHEMA = Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
JACOBI = {"experiment.coupling": "jacobi", "experiment.stop": 2.0}


@pytest.fixture(scope="module")
def scenario_of(project_fmu_cache):
    def load(**overrides):
        return load_scenario(resolve_scenario("modified_straight"), {**JACOBI, **overrides})
    return load


def _ssd(scenario) -> ET.Element:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExportWarning)
        return ET.fromstring(system_structure(scenario))


def _find(element, path):
    return element.findall(path, NS)


def test_ssd_is_valid_against_the_ssp_1_0_schema(scenario_of):
    schema = etree.XMLSchema(file=str(SCHEMA))
    for overrides in ({}, {"connections.0.delay": 0.02}, {"components.controller.step_multiple": 2}):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ExportWarning)
            ssd = system_structure(scenario_of(**overrides))
        assert schema.validate(etree.fromstring(ssd)), schema.error_log
    for good, bad in ((b' version="1.0" name=', b" name="), (b'kind="output"', b'kind="out"'),
                      (b"<ssc:Real unit", b"<ssc:Float unit")):
        assert good in ssd
        assert not schema.validate(etree.fromstring(ssd.replace(good, bad, 1)))


def test_ssd_prefixes_version_and_default_experiment(scenario_of):
    scenario = scenario_of()
    ssd = system_structure(scenario)
    assert ssd.startswith(b'<?xml version="1.0" encoding="UTF-8"?>\n<ssd:SystemStructureDescription ')
    assert b"<ssc:Real" in ssd and b"<ssv:ParameterSet" in ssd
    root = ET.fromstring(ssd)
    assert root.get("version") == "1.0"
    default = root.find("ssd:DefaultExperiment", NS)
    assert float(default.get("startTime")) == 0.0 and float(default.get("stopTime")) == 2.0
    (step,) = _find(default, "ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']/"
                             "osp:Algorithm/osp:FixedStepAlgorithm")
    assert float(step.get("baseStepSize")) == 0.01


def test_a_typed_connector_with_unit_for_every_connected_variable(scenario_of):
    scenario = scenario_of()
    root = _ssd(scenario)
    for c in scenario.connections:
        for comp, var, kind in ((c.src, c.src_var, "output"), (c.dst, c.dst_var, "input")):
            (connector,) = _find(root, f".//ssd:Component[@name='{comp}']/ssd:Connectors/"
                                       f"ssd:Connector[@name='{var}']")
            assert connector.get("kind") == kind
            (typed,) = list(connector)
            assert typed.tag == f"{{{NS['ssc']}}}Real"
            md = read_model_description(str(scenario.components[comp].fmu))
            unit = {v.name: v.unit for v in md.modelVariables}[var]
            assert typed.get("unit") == unit
    n_connectors = len(_find(root, ".//ssd:Connector"))
    assert n_connectors == 2 * len(scenario.connections) == 8
    used = {e.get("unit") for e in root.iter(f"{{{NS['ssc']}}}Real")}
    defined = {u.get("name") for u in _find(root, "ssd:Units/ssc:Unit")}
    assert used == defined == {"rad", "rad/s"}
    (rad_s,) = _find(root, "ssd:Units/ssc:Unit[@name='rad/s']/ssc:BaseUnit")
    assert rad_s.attrib == {"rad": "1", "s": "-1"}


def test_one_parameter_set_per_component_with_the_typed_start_values(scenario_of):
    scenario = scenario_of(**{"components.plant.start.seed": 7})
    root = _ssd(scenario)
    for name, comp in scenario.components.items():
        sets = _find(root, f".//ssd:Component[@name='{name}']/ssd:ParameterBindings/"
                           "ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet")
        assert len(sets) == 1 and sets[0].get("name") == PARAMETER_SET
        values = {}
        for p in _find(sets[0], "ssv:Parameters/ssv:Parameter"):
            (typed,) = list(p)
            kind = typed.tag.split("}")[1]
            var = comp.variables[p.get("name")]
            # an Enumeration as the FMU is set: ssv:Integer of its item's value
            assert kind == ("Integer" if var.type == "Enumeration" else var.type)
            text = typed.get("value")
            values[p.get("name")] = {"Real": float, "Integer": int, "String": str}[kind](text)
        assert values == {k: comp.variables[k].fmi_value(v)
                          for k, v in exported_start(comp).items()}
    plant = scenario.components["plant"].start
    assert plant["integrator"] == "rk4" and plant["seed"] == 7 and plant["theta0"] == 0.02
    # libcosim and ecos ignore FMI 2.0 Enumerations: one at the FMU's start is left out
    assert "integrator" not in exported_start(scenario.components["plant"])


def test_value_text_round_trips_each_fmi_type():
    assert float(value_text("Real", 0.1 + 0.2)) == 0.1 + 0.2
    assert value_text("Real", 3) == "3.0"
    assert value_text("Integer", 42) == "42"
    assert value_text("Boolean", True) == "true" and value_text("Boolean", False) == "false"
    assert value_text("String", "rk4") == "rk4"


def test_a_delay_becomes_an_annotation_and_a_warning(scenario_of, tmp_path):
    scenario = scenario_of(**{"connections.0.delay": 0.02})
    with pytest.warns(ExportWarning, match=r"plant\.theta_measured -> "
                                           r"controller\.theta_measured: delay 0\.02 s"):
        ssp = write_ssp(scenario, tmp_path / "delayed.ssp")
    root = ET.fromstring(zipfile.ZipFile(ssp).read(SSD_NAME))
    connections = _find(root, "ssd:System/ssd:Connections/ssd:Connection")
    annotated = [c for c in connections if c.find("ssd:Annotations", NS) is not None]
    assert [c.get("endConnector") for c in annotated] == ["theta_measured"]
    (delay,) = _find(annotated[0], f"ssd:Annotations/ssc:Annotation[@type='{DELAY_ANNOTATION}']/"
                                   "bikefmu:Delay")
    assert float(delay.get("seconds")) == 0.02 and delay.get("steps") == "2"


def test_jacobi_without_delays_exports_without_warnings(scenario_of, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", ExportWarning)
        write_ssp(scenario_of(), tmp_path / "s.ssp")
        write_osp(scenario_of(), tmp_path / "osp")


def test_step_multiple_and_coupling_are_warned(scenario_of, tmp_path):
    scenario = scenario_of(**{"components.controller.step_multiple": 2,
                              "experiment.coupling": "gauss-seidel"})
    with pytest.warns(ExportWarning) as record:
        ssp = write_ssp(scenario, tmp_path / "multirate.ssp")
    root = ET.fromstring(zipfile.ZipFile(ssp).read(SSD_NAME))
    messages = [str(w.message) for w in record]
    assert len(messages) == 2
    assert any("components.controller.step_multiple = 2" in m for m in messages)
    assert any("'gauss-seidel'" in m and "Jacobi" in m for m in messages)
    (hint,) = _find(root, ".//ssd:Component[@name='controller']/ssd:Annotations/ssc:Annotation/"
                          "osp:StepSizeHint")
    assert float(hint.get("value")) == 0.02
    assert not _find(root, ".//ssd:Component[@name='plant']/ssd:Annotations")


def test_package_layout_and_identical_bytes(scenario_of, tmp_path):
    scenario = scenario_of()
    a = write_ssp(scenario, tmp_path / "a.ssp")
    b = write_ssp(scenario_of(), tmp_path / "b.ssp")
    assert a.read_bytes() == b.read_bytes()
    with zipfile.ZipFile(a) as zf:
        assert sorted(zf.namelist()) == [SSD_NAME, "resources/BicyclePlant.fmu",
                                         "resources/SteeringController.fmu"]
        assert zf.read("resources/BicyclePlant.fmu") == \
            scenario.components["plant"].fmu.read_bytes()
        assert zf.read(SSD_NAME) == system_structure(scenario)
    c = write_ssp(scenario_of(**{"components.plant.start.theta0": 0.03}), tmp_path / "c.ssp")
    assert c.read_bytes() != a.read_bytes()


def test_two_components_of_one_fmu_share_one_resource(scenario_of, tmp_path):
    fmu = scenario_of().components["controller"].fmu
    path = tmp_path / "twins.toml"
    path.write_text(f'[components.a]\nfmu = "{fmu}"\n[components.b]\nfmu = "{fmu}"\n'
                    '[[connections]]\nfrom = "a.steer_command"\nto = "b.theta_measured"\n'
                    '[experiment]\nstop = 1.0\ncoupling = "jacobi"\n')
    ssp = write_ssp(load_scenario(path), tmp_path / "twins.ssp")
    root = ET.fromstring(zipfile.ZipFile(ssp).read(SSD_NAME))
    sources = [c.get("source") for c in _find(root, ".//ssd:Component")]
    assert sources == ["resources/SteeringController.fmu"] * 2
    assert not _find(root, ".//ssd:ParameterBindings")


def test_osp_structure(scenario_of, tmp_path):
    scenario = scenario_of(**{"components.controller.step_multiple": 2})
    with pytest.warns(ExportWarning) as record:
        xml = write_osp(scenario, tmp_path / "osp")
    assert [str(w.message).split(":")[0] for w in record] == [
        "components.controller.step_multiple = 2"]
    assert xml == tmp_path / "osp" / OSP_FILE
    assert sorted(p.name for p in xml.parent.iterdir()) == [
        "BicyclePlant.fmu", OSP_FILE, "SteeringController.fmu"]
    q = {"o": OSP_NS}
    root = ET.parse(xml).getroot()
    assert root.tag == f"{{{OSP_NS}}}OspSystemStructure" and root.get("version") == "0.1"
    assert [e.tag.split("}")[1] for e in root] == ["StartTime", "BaseStepSize", "Algorithm",
                                                   "Simulators", "Connections"]
    assert float(root.findtext("o:BaseStepSize", namespaces=q)) == 0.01
    assert root.findtext("o:Algorithm", namespaces=q) == "fixedStep"
    for name, comp in scenario.components.items():
        (sim,) = root.findall(f"o:Simulators/o:Simulator[@name='{name}']", q)
        assert sim.get("source") == comp.fmu.name
        values = {iv.get("variable"): (iv[0].tag.split("}")[1], iv[0].get("value"))
                  for iv in sim.findall("o:InitialValues/o:InitialValue", q)}
        kinds = {k: "Integer" if v.type == "Enumeration" else v.type  # an item's value
                 for k, v in comp.variables.items()}
        assert values == {k: (kinds[k], value_text(kinds[k], comp.variables[k].fmi_value(v)))
                          for k, v in exported_start(comp).items()}
    assert root.find("o:Simulators/o:Simulator[@name='controller']", q).get("stepSize") == "0.02"
    assert root.find("o:Simulators/o:Simulator[@name='plant']", q).get("stepSize") is None
    pairs = [tuple((v.get("simulator"), v.get("name")) for v in vc)
             for vc in root.findall("o:Connections/o:VariableConnection", q)]
    assert pairs == [((c.src, c.src_var), (c.dst, c.dst_var)) for c in scenario.connections]


def _cli(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        status = main(list(argv))
    return status, out.getvalue(), err.getvalue()


def test_cli_export_ssp_and_osp(project_fmu_cache, tmp_path):
    ssp = tmp_path / "system.ssp"
    status, out, err = _cli("export", "ssp", "modified_straight", "-o", str(ssp),
                            "--set", "experiment.stop=2", "--set", "connections.0.delay=0.02")
    assert status == 0 and out.strip() == str(ssp)
    assert "bikefmu export: warning: connection plant.theta_measured -> " in err
    assert "'feedthrough'" in err  # the shipped scenario's coupling
    root = ET.fromstring(zipfile.ZipFile(ssp).read(SSD_NAME))
    assert float(root.find("ssd:DefaultExperiment", NS).get("stopTime")) == 2.0
    status, out, err = _cli("export", "osp", "modified_straight", "-o", str(tmp_path / "o"))
    assert status == 0 and out.strip() == str(tmp_path / "o" / OSP_FILE)
    assert "OSP has no" not in err and "libcosim steps Jacobi-style" in err


@pytest.mark.parametrize("argv, message", [
    (["ssp", "no_such_scenario", "-o", "{tmp}/x.ssp"],
     "no_such_scenario: scenario file does not exist"),
    (["ssp", "modified_straight", "-o", "{tmp}/missing/x.ssp"],
     "{tmp}/missing/x.ssp: cannot write: No such file"),
    (["ssp", "modified_straight", "-o", "{tmp}/x.ssp", "--set", "experiment.stpo=1"],
     "modified_straight.toml: experiment.stpo: unknown key (did you mean 'stop'"),
    (["ssp", "modified_straight", "-o", "{tmp}/x.ssp", "--set", "stop"],
     "--set 'stop': expected KEY=VALUE"),
    (["ssp", "modified_straight", "-o", "{tmp}/x.ssp", "--set", "experiment.stop=1",
      "--set", "experiment.stop=2"], "--set experiment.stop: given twice"),
    (["osp", "modified_straight", "-o", "{tmp}/file"], "{tmp}/file: cannot write"),
    (["modelica", "--params", "{tmp}/none.toml", "-o", "{tmp}/P.mo"], "{tmp}/none.toml"),
])
def test_cli_bad_input_is_one_line_and_status_2(project_fmu_cache, tmp_path, argv, message):
    (tmp_path / "file").write_text("a file, not a directory")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    status, out, err = _cli("export", *argv)
    assert status == 2 and out == ""
    assert err.startswith("bikefmu export: error: ") and err.count("\n") == 1
    assert message.replace("{tmp}", str(tmp_path)) in err
    assert not (tmp_path / "x.ssp").exists()


def test_an_event_is_warned_and_not_exported(scenario_of, tmp_path):
    scenario = scenario_of(events=[{"at": 0.5, "set": {"plant.gyro_drift": -0.02}}])
    for write, target in ((write_ssp, "SSP"), (write_osp, "OSP")):
        with pytest.warns(ExportWarning, match=rf"events\[0\] \(t = 0\.5 s: plant\.gyro_drift = "
                                               rf"-0\.02\): {target} has no events"):
            write(scenario, tmp_path / f"events.{target.lower()}")


def test_an_enumeration_away_from_its_start_is_exported_and_warned(scenario_of, tmp_path):
    """libcosim and ecos ignore FMI 2.0 Enumerations: law 'linear' (the FMU starts at
    'modified') is written as ssv:Integer 1 for the engines that set it, with a warning."""
    scenario = scenario_of(**{"experiment.coupling": "jacobi",
                              "components.controller.start.law": "linear"})
    with pytest.warns(ExportWarning, match=r"components\.controller\.start\.law = 'linear': an "
                      r"FMI 2\.0 Enumeration, which libcosim and ecos ignore \(they run with "
                      r"its start value 'modified'\); exported as the Integer 1"):
        write_ssp(scenario, tmp_path / "linear.ssp")
    assert exported_start(scenario.components["controller"])["law"] == "linear"
