"""FMU overhead of the plant and controller FMUs in FMPy (run: python benchmarks/bench_fmu.py).

Builds BicyclePlant.fmu and SteeringController.fmu into a temporary directory, then measures in
this run:

(a) the plant FMU in mode 'servo' stepped with ``fmpy.fmi2.FMU2Slave``: per communication step
    setReal(steer_command, wheel_speed_command), doStep, getReal(all Real outputs, so the
    steer torque is computed every step) and, column (a1), getReal(theta, theta_measured,
    delta_measured) only (what a controller needs); closed loop steer_command = -4 theta + 0,
    wheel speed 7 rad/s, theta0 = 0.05, 2 s simulated, h = 1 ms and h = 10 ms, for both
    integrators ('dop853' and 'rk4' with 1 ms substeps);
(b) the same steps in-process, without FMI: the slave's own ``Plant`` class (same vector field,
    same integrator), once ``advance`` only and once ``advance`` + ``steer_torque``
    (the model work an all-outputs step does besides bookkeeping);
(c) the controller FMU: setReal(theta_measured, delta_measured), doStep, getReal(steer_command,
    wheel_speed_command) at h = 1 ms.

Each figure is the median over REPEATS runs of the mean wall time per step.  The overhead ratio
(a - b) / b is printed against the in-process figure with the torque.  Nothing is asserted.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from _common import print_header
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from fmu_controller.build import build_controller_fmu
from fmu_plant.fmu.build import build_plant_fmu
from fmu_plant.fmu.plant import Inputs, Plant
from fmu_plant.fmu.variables import defaults
from fmu_plant.model.whipple import Bicycle

STOP = 2.0
THETA0 = 0.05
GAIN = -4.0
OMEGA = 7.0
REPEATS = 5


class Fmu:
    """An FMU2Slave instance with name -> value reference lookup."""

    def __init__(self, path: Path, unzipdir: str, name: str):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.outputs = [v.valueReference for v in self.md.modelVariables
                        if v.causality == "output" and v.type == "Real"]
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=unzipdir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=name)
        self.slave.instantiate()

    def init(self, reals: dict[str, float], strings: dict[str, str] | None = None) -> None:
        s = self.slave
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        if reals:
            s.setReal([self.vr[k] for k in reals], list(reals.values()))
        if strings:
            s.setString([self.vr[k] for k in strings], list(strings.values()))
        s.exitInitializationMode()

    def free(self) -> None:
        self.slave.terminate()
        self.slave.freeInstance()


def plant_fmu_per_step(path: Path, unzipdir: str, integrator: str, h: float,
                       all_outputs: bool = True) -> float:
    fmu = Fmu(path, unzipdir, "plant")
    fmu.init({"theta0": THETA0, "wheel_speed_command": OMEGA}, {"integrator": integrator})
    s, vr = fmu.slave, fmu.vr
    inputs = [vr["steer_command"], vr["wheel_speed_command"]]
    outputs = (fmu.outputs if all_outputs else
               [vr["theta"], vr["theta_measured"], vr["delta_measured"]])
    i_theta = outputs.index(vr["theta"])
    n = round(STOP / h)
    theta = THETA0
    t0 = time.perf_counter()
    for k in range(n):
        s.setReal(inputs, [GAIN * theta + 0.0, OMEGA])
        s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        theta = s.getReal(outputs)[i_theta]
    per_step = (time.perf_counter() - t0) / n
    fmu.free()
    return per_step


def in_process_per_step(integrator: str, h: float, with_torque: bool) -> float:
    plant = Plant(defaults() | {"theta0": THETA0, "integrator": integrator})
    z = [THETA0, 0.0, 0.0, 0.0, OMEGA, 0.0, 0.0, 0.0]
    n = round(STOP / h)
    t0 = time.perf_counter()
    for k in range(n):
        inputs = Inputs(GAIN * z[0] + 0.0, OMEGA)
        z = plant.advance(k * h, h, z, inputs)
        if with_torque:
            plant.steer_torque(z, inputs)
    return (time.perf_counter() - t0) / n


def controller_fmu_per_step(path: Path, unzipdir: str, h: float, n: int = 20000,
                            reals: dict[str, float] | None = None,
                            strings: dict[str, str] | None = None) -> float:
    fmu = Fmu(path, unzipdir, "ctl")
    fmu.init(reals or {}, strings)
    s, vr = fmu.slave, fmu.vr
    inputs = [vr["theta_measured"], vr["delta_measured"]]
    outputs = [vr["steer_command"], vr["wheel_speed_command"]]
    theta = THETA0
    t0 = time.perf_counter()
    for k in range(n):
        s.setReal(inputs, [theta, 0.0])
        s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        _steer, _ = s.getReal(outputs)
        theta = 0.999 * theta
    per_step = (time.perf_counter() - t0) / n
    fmu.free()
    return per_step


def median(f, *args) -> float:
    f(*args)  # warm-up
    return statistics.median(f(*args) for _ in range(REPEATS))


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="bikefmu_bench_") as tmp:
        out = Path(tmp)
        plant_path = build_plant_fmu(out)
        ctl_path = build_controller_fmu(out)
        plant_dir = extract(str(plant_path), unzipdir=str(out / "plant"))
        ctl_dir = extract(str(ctl_path), unzipdir=str(out / "ctl"))
        accel = Bicycle().ext is not None
        print(f"plant FMU, mode 'servo', closed loop steer_command = {GAIN:g} theta, "
              f"wheel speed {OMEGA:g} rad/s, theta0 = {THETA0:g}, {STOP:g} s simulated; "
              f"median of {REPEATS} runs; compiled accelerator: {'yes' if accel else 'no'}")
        header = (f"{'integrator':>10}  {'h':>6}  {'steps':>5}  {'(a) FMU':>10}  "
                  f"{'(a1) FMU 3 out':>14}  {'(b) advance':>12}  {'(b) +torque':>12}  "
                  f"{'(a-b)/b +tq':>12}")
        print_header(header)
        for integrator in ("dop853", "rk4"):
            for h in (0.001, 0.01):
                a = median(plant_fmu_per_step, plant_path, plant_dir, integrator, h)
                a1 = median(plant_fmu_per_step, plant_path, plant_dir, integrator, h, False)
                b = median(in_process_per_step, integrator, h, False)
                bt = median(in_process_per_step, integrator, h, True)
                print(f"{integrator:>10}  {h * 1e3:>4g}ms  {round(STOP / h):>5}  "
                      f"{a * 1e6:>8.1f}us  {a1 * 1e6:>12.1f}us  {b * 1e6:>10.1f}us  "
                      f"{bt * 1e6:>10.1f}us  {(a - bt) / bt:>11.1%}")
        c = median(controller_fmu_per_step, ctl_path, ctl_dir, 0.001)
        print()
        print(f"controller FMU, h = 1 ms: setReal(2) + doStep + getReal(2) = {c * 1e6:.1f} us "
              f"per step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
