"""Monte-Carlo studies (cosim.studies.montecarlo, cosim.studies.outcomes, 'bikefmu
montecarlo'): study files, outcome classes, Wilson intervals, and results that do not depend
on the number of workers or on a retried run."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import CLOSED_LOOP_CONNECTIONS, read_by_every_reader
from fault_injection import KillWorker

from cosim.cli import main
from cosim.studies import montecarlo
from cosim.studies.montecarlo import StudyError, load_study, run_study, summarise, wilson
from cosim.studies.outcomes import Outcomes, tail_curvature

pytestmark = pytest.mark.usefixtures("project_fmu_cache")

SCENARIO = """\
description = "montecarlo test scenario"
[components.plant]
type = "plant"
start = { theta0 = 0.02, gyro_drift = 0.0, integrator = "rk4", max_substep = 0.0025 }
[components.controller]
type = "controller"
start = { law = "modified", c1 = -4.0, c0 = 0.0, omega0 = 7.0, eps = 0.01, delta1 = 0.05 }
""" + CLOSED_LOOP_CONNECTIONS + """
[experiment]
stop = 2.0
step = 0.01
"""

STUDY = """\
description = "test study"
scenario = "base.toml"
samples = 3
seed = 42
[set]
"components.plant.start.noise_std" = 0.001
[grid]
"components.controller.start.law" = ["linear", "modified"]
[random]
"components.plant.start.gyro_drift" = "uniform(-0.03, 0.03)"
"components.plant.start.I_f_yy" = "relative_uniform(0.2)"
"components.plant.start.m_s" = "normal(13.249, 0.2, low=12.9, high=13.6)"
[outcomes]
tail = 1.0
"""


@pytest.fixture
def study_file(tmp_path):
    (tmp_path / "base.toml").write_text(SCENARIO)
    path = tmp_path / "study.toml"
    path.write_text(STUDY)
    return path


def test_wilson_interval():
    assert wilson(0, 10) == pytest.approx((0.0, 0.27753279986288634))
    lo, hi = wilson(5, 10)
    assert (lo, hi) == pytest.approx((0.23659309051256008, 0.7634069094874399))
    assert wilson(20, 20)[1] == 1.0 and math.isnan(wilson(0, 0)[0])


def fake(t, theta, x=None, y=None, psi=None, status="ok", reason=""):
    cols = ["time", "plant.theta", "plant.x", "plant.y", "plant.psi"]
    data = np.zeros(len(t), dtype=[(c, "f8") for c in cols])
    data["time"], data["plant.theta"] = t, theta
    for name, v in (("plant.x", x), ("plant.y", y), ("plant.psi", psi)):
        if v is not None:
            data[name] = v
    return SimpleNamespace(data=data, status=status, reason=reason)


def test_outcome_classes_of_synthetic_runs():
    t = np.linspace(0.0, 30.0, 3001)
    scenario = SimpleNamespace(components={"plant": SimpleNamespace(
        name="plant", model_name="BicyclePlant")})
    rules = Outcomes(tail=10.0, straight_curvature=0.02, weave_amplitude=0.005)
    ok = {"status": "ok", "fallen": False}
    radius, speed = 5.0, 2.0  # a circle of 5 m: curvature 0.2 1/m
    ang = speed * t / radius
    circle = fake(t, np.full_like(t, -0.1), radius * np.sin(ang), radius * (1 - np.cos(ang)),
                  ang)
    out = rules(scenario, circle, ok)
    assert out["outcome"] == "circle"
    assert out["tail_curvature"] == pytest.approx(0.2, rel=1e-3)
    straight = fake(t, 1e-4 * np.sin(t), speed * t, 0 * t, 0 * t)
    assert rules(scenario, straight, ok)["outcome"] == "straight"
    weave = fake(t, 0.05 * np.sin(2.0 * t), speed * t, 0 * t, 0 * t)
    out = rules(scenario, weave, ok)
    assert out["outcome"] == "weave" and out["tail_amplitude"] == pytest.approx(0.05, rel=1e-3)
    assert rules(scenario, weave, {"status": "failed", "fallen": True})["outcome"] == "fell"
    assert rules.failed({"status": "failed", "fallen": False})["outcome"] == "failed"
    assert math.isnan(out["final_intercept_error"])  # no controller
    assert math.isnan(tail_curvature(t, 0 * t, 0 * t, 0 * t, 5.0))


def test_summary_per_grid_point():
    rows = [{"g": g, "outcome": o, "final_intercept_error": e, "settling_time": 1.0}
            for g, o, e in [(1, "straight", 0.1), (1, "circle", 0.3), (2, "weave", np.nan)]]
    s = summarise(rows, ["g"])
    assert [r["g"] for r in s] == [1, 2] and s[0]["runs"] == 2
    assert s[0]["p_straight"] == 0.5 and s[0]["p_circle_low"] == wilson(1, 2)[0]
    assert s[0]["final_intercept_error_mean"] == pytest.approx(0.2)
    assert s[1]["p_weave"] == 1.0 and math.isnan(s[1]["final_intercept_error_mean"])


@pytest.mark.parametrize("text, message", [
    ('scenario = "base.toml"\nsamples = 0', "samples"),
    ('scenario = "base.toml"\nsamples = 2\nrandom = { "a.b" = "uniform(1)" }', "random.a.b"),
    ('scenario = "base.toml"\nsamples = 2\ninvalid = "drop"', "invalid"),
    ('scenario = "base.toml"\nsamples = 2\ncolour = 1', "unknown key"),
    ('samples = 2', "scenario: missing"),
    ('scenario = "base.toml"\nsamples = 2\nkind = "lottery"', "kind"),
    ('scenario = "base.toml"\nsamples = 2\n[grid]\nx = [1]\n[plots]\nx = "y"', "plots.x"),
    ('kind = "critical-speed"\nsamples = 2\nc1 = 1.0', "c1"),
])
def test_bad_study_files(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(StudyError, match=message):
        load_study(path)


def test_the_shipped_studies_load():
    names = montecarlo.shipped_studies()
    assert {"critical-speed", "drift-robustness"} <= set(names)
    study = load_study(montecarlo.resolve_study("drift-robustness"))
    assert study.grid["components.controller.start.omega0"] == [6.0, 6.25, 6.5, 7.0]
    assert len(study.random) == 16 and study.invalid == "redraw"


def test_jobs_share_their_samples_across_grid_points_and_get_valid_bicycles(study_file):
    study = load_study(study_file)
    jobs, _ = montecarlo.study_jobs(study)
    assert len(jobs) == 6 and [j.index for j in jobs] == list(range(6))
    lin, mod = jobs[:3], jobs[3:]
    drift = "components.plant.start.gyro_drift"
    assert [j.overrides[drift] for j in lin] == [j.overrides[drift] for j in mod]
    assert len({j.overrides["components.plant.start.seed"] for j in lin}) == 3
    for j in jobs:  # the paper set's I_f_yy may grow only up to 2 I_f_xx = 0.0586
        assert 0.8 * 0.0584 <= j.overrides["components.plant.start.I_f_yy"] <= 0.0586
        assert 12.9 <= j.overrides["components.plant.start.m_s"] <= 13.6
        assert j.overrides["outputs.variables"] == [
            "plant.theta", "plant.psi", "plant.x", "plant.y", "plant.fallen",
            "controller.intercept"]


@pytest.mark.dask
@pytest.mark.fault_injection
@pytest.mark.slow
def test_results_do_not_depend_on_workers_or_on_a_retried_run(study_file, tmp_path):
    """1 worker, 3 workers, and 2 workers with a run that kills its worker the first time:
    byte-identical CSVs."""
    study = load_study(study_file)
    one = run_study(study, workers=1, csv=tmp_path / "one.csv", progress=False)
    run_study(study, workers=3, csv=tmp_path / "three.csv", progress=False, batch_size=1)
    jobs, _ = montecarlo.study_jobs(study)
    drift = jobs[4].overrides["components.plant.start.gyro_drift"]  # sample 1, modified law
    run_study(study, workers=2, csv=tmp_path / "retried.csv", progress=False, batch_size=2,
              simulate=KillWorker("components.plant.start.gyro_drift", drift,
                                  str(tmp_path / "killed")))
    assert (tmp_path / "killed").is_file()
    text = (tmp_path / "one.csv").read_bytes()
    assert text == (tmp_path / "three.csv").read_bytes() == \
        (tmp_path / "retried.csv").read_bytes()
    assert len(text.decode().splitlines()) == 7
    assert all(r["status"] == "ok" for r in one.rows)
    law = {r["components.controller.start.law"] for r in one.rows}
    assert law == {"linear", "modified"} and len(one.summary) == 2


@pytest.mark.dask
@pytest.mark.slow
def test_cli_montecarlo(study_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["montecarlo", str(study_file), "--samples", "2", "--workers", "2",
                 "--quiet", "--output-dir", str(out)]) == 0
    text = capsys.readouterr().out
    assert "law = linear:" in text and "law = modified:" in text
    assert len((out / "study_runs.csv").read_text().splitlines()) == 5
    summary = (out / "study_summary.csv").read_text().splitlines()
    assert summary[0].startswith('"components.controller.start.law","runs","p_straight",')
    runs = read_by_every_reader(out / "study_runs.csv")
    assert len(runs) == 4 and runs["fallen"].dtype == np.int64  # Booleans 0/1
    assert set(runs["fallen"]) <= {0, 1} and set(runs["status"]) == {"ok"}
    assert list(read_by_every_reader(out / "study_summary.csv")["runs"]) == [2, 2]
    for name in ("study_probabilities.png", "study_final_intercept_error.png"):
        assert (out / name).is_file()
    assert main(["montecarlo", "--list"]) == 0
    assert "critical-speed:" in capsys.readouterr().out
    assert main(["montecarlo", str(study_file), "--samples", "0"]) == 2
    assert main(["montecarlo", str(study_file), "--scheduler", "tcp://127.0.0.1:1",
                 "--workers", "2"]) == 2
    assert "--workers sizes the embedded local cluster" in capsys.readouterr().err
    assert main(["montecarlo", "no_such_study"]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.parametrize("text, message", [
    ("[outcomes]\ntail = 0", "outcomes.tail: 0 is not allowed; allowed: a finite number > 0"),
    ("[outcomes]\ntail = -5.0", "outcomes.tail: -5.0 is not allowed"),
    ("[outcomes]\nweave_amplitude = nan", "outcomes.weave_amplitude: nan is not allowed"),
    ("[outcomes]\nstraight_curvature = -0.02", "outcomes.straight_curvature: -0.02 is not"),
    ("[outcomes]\nweave_amplitude = true", "outcomes.weave_amplitude: True is not allowed"),
    ("[outcomes]\ntial = 1.0", ("outcomes.tial: unknown key; allowed: tail, "
                               "straight_curvature, weave_amplitude$")),
    (('[set]\n"components.plant.start.gyro_drift" = 0.01\n[random]\n'
     '"components.plant.start.gyro_drift" = "uniform(-0.03, 0.03)"'),
     r"random.components.plant.start.gyro_drift: also in \[set\]"),
    ('[set]\n"experiment.stop" = 1.0\n[grid]\n"experiment.stop" = [1.0, 2.0]',
     r"grid.experiment.stop: also in \[set\]"),
    (('[grid]\n"components.plant.start.w" = [1.0]\n[random]\n'
     '"components.plant.start.w" = "uniform(1.0, 1.1)"'),
     r"random.components.plant.start.w: also in \[grid\]"),
])
def test_study_tables_are_range_checked_and_disjoint(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text('scenario = "base.toml"\nsamples = 2\n' + text)
    with pytest.raises(StudyError, match=message) as refused:
        load_study(path)
    assert "Outcomes" not in str(refused.value) and "__init__" not in str(refused.value)


def test_a_window_that_cannot_hold_two_samples_is_refused(study_file):
    from cosim.studies.montecarlo import study_jobs

    text = study_file.read_text().replace("tail = 1.0", "tail = 0.005")
    study_file.write_text(text)
    with pytest.raises(StudyError, match=r"outcomes.tail: 0.005 s holds one sample of the "
                                         r"runs' step 0.01 s; allowed: at least one step"):
        study_jobs(load_study(study_file))
    study_file.write_text(text.replace("tail = 0.005", "tail = 0.01"))
    jobs, _ = study_jobs(load_study(study_file))
    assert len(jobs) == 6


@pytest.mark.parametrize("text, samples, message", [
    ('scenario = "base.toml"', None, "samples: missing; allowed: an integer from 1 to 1000000"),
    ('scenario = "base.toml"\nsamples = 1000000000000', None,
     "samples: 1000000000000 is not allowed; allowed: an integer from 1 to 1000000"),
    ('scenario = "base.toml"\nsamples = 2', 10**12, "samples: 1000000000000 is not allowed"),
    ('scenario = "base.toml"\nsamples = 500000\n[grid]\n"experiment.stop" = [1.0, 2.0, 3.0]',
     None, "500000 samples at 3 grid points are 1500000 runs; allowed: at most 1000000 runs"),
    ("", None, "empty study file; a co-simulation study needs scenario and samples"),
])
def test_samples_are_bounded_and_missing_keys_named(tmp_path, text, samples, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(StudyError, match=message):
        load_study(path, samples)


@pytest.mark.parametrize("case", ["directory", "empty", "outcome key", "samples"])
def test_bad_study_paths_and_files_are_one_line(tmp_path, capsys, case):
    from cosim.cli import main

    path = tmp_path / "study.toml"
    if case == "directory":
        path.mkdir()
    else:
        (tmp_path / "base.toml").write_text(SCENARIO)
        path.write_text({"empty": "", "outcome key": STUDY + "colour = 1\n",
                         "samples": STUDY.replace("samples = 3", "samples = 10000000")}[case])
    assert main(["montecarlo", str(path), "--quiet", "--output-dir",
                 str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("bikefmu montecarlo: error: ")
    assert {"directory": "is a directory; allowed: a study file",
            "empty": "empty study file",
            "outcome key": "outcomes.colour: unknown key; allowed: tail,",
            "samples": "samples: 10000000 is not allowed"}[case] in err
    assert not (tmp_path / "out").exists()
