"""Flatten a Modelica model with rumoca and evaluate its derivatives with pymoca, in a subprocess.

``check_model(model, points, work)`` runs this file as a script in a child process (both tools
are native code: a crash fails one test, not pytest) and returns its JSON answer:

* rumoca (``Session(roots).loads``) compiles the model to its DAE: ``structure`` has the
  counts of states, algebraics, equations and unknowns and ``is_balanced``; an unbalanced model
  is a compile error, reported as ``{"is_balanced": false, "error": message}``; ``parameters``
  maps each parameter to its unit, description and value, ``inputs``/``outputs``/``states``
  list the names.
* pymoca reads rumoca's flat Modelica (pymoca 0.12 drops components whose type is a connector
  declared as ``connector RealInput = input Real``, as in the Modelica Standard Library; in the
  flat model they are plain ``input``/``output`` variables).  Its CasADi backend gives the DAE
  residual F(der(x), x, z, u, p) = 0.  At each point (states, inputs, parameter overrides) the
  unknowns w = (der(x), z) are solved by Newton's method (``casadi.rootfinder``) from a start
  where every explicit equation ``v = expr`` has been swept until its value is stable (the pitch
  mu starts at the model's start value); the answer has der(x), the algebraics named in
  ``algebraics`` and the residual norm.

``simulate_model(model, wrapper, variables, work, stop=...)`` compiles the model with a
wrapper model (for example one instance with its inputs bound to constants: rumoca 0.10
simulates no time-varying inputs) and simulates it with rumoca's BDF solver (rtol 1e-10,
atol 1e-12); the answer has ``time`` and the wrapper's ``variables``.

pymoca 0.12 maps Modelica's ``/`` to ``MX.__div__``, which CasADi 3.8 no longer has: the child
aliases it to ``__truediv__`` before importing pymoca.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

TIMEOUT = 300  # s
SIM_RTOL, SIM_ATOL = 1e-10, 1e-12
NEWTON_TOL = 1e-13
SWEEPS = 500  # explicit-equation sweeps at most (the longest chain of definitions is shorter)


class FrontendError(RuntimeError):
    """The child process failed or timed out (the message has its exit status and stderr)."""


def check_model(model: Path, points: list[dict], work: Path, *, library: Path | None = None,
                algebraics: tuple[str, ...] = ("mu", "steer_torque")) -> dict:
    """Structure of ``model`` (model name = file stem) and its DAE solved at ``points``.

    A point is ``{"states": {...}, "inputs": {...}, "parameters": {...}}`` (overrides of the
    model's parameter values); the answer's ``points`` has ``{"der": {...}, "algebraics": {...},
    "residual": float}`` for each (none if the model is not balanced).
    """
    return _child({"task": "check", "model": str(model), "library": library and str(library),
                   "flat": str(work / "flat" / model.name), "points": points,
                   "algebraics": list(algebraics)}, work, model.stem)


def simulate_model(model: Path, wrapper: str, variables: list[str], work: Path, *,
                   stop: float, dt: float) -> dict:
    """``{"time": [...], name: [...]}``: rumoca's simulation of the model ``Drive`` in
    ``wrapper`` (Modelica source) next to ``model``, sampled every dt up to stop (s)."""
    return _child({"task": "simulate", "model": str(model), "wrapper": wrapper,
                   "variables": variables, "stop": stop, "dt": dt}, work, f"{model.stem}_sim")


def _child(task: dict, work: Path, name: str) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    request = work / f"{name}_request.json"
    answer = work / f"{name}_answer.json"
    request.write_text(json.dumps(task))
    try:
        done = subprocess.run([sys.executable, __file__, str(request), str(answer)],
                              check=False, capture_output=True, text=True, timeout=TIMEOUT)
    except subprocess.TimeoutExpired as exc:
        raise FrontendError(f"Modelica front ends timed out after {TIMEOUT} s") from exc
    if done.returncode != 0:
        raise FrontendError(f"Modelica front ends failed (exit {done.returncode}):\n"
                            f"{done.stderr[-3000:]}")
    return json.loads(answer.read_text())


def _rumoca(model: Path, library: str | None, flat: Path) -> dict:
    import rumoca
    session = rumoca.Session(roots=[library] if library else None)
    try:
        compiled = session.loads(model.read_text(encoding="utf-8"), model=model.stem,
                                 filename=model.name)
    except rumoca.RumocaError as exc:
        return {"structure": {"is_balanced": False, "error": str(exc)}}
    s = compiled.structure()
    flat.parent.mkdir(parents=True, exist_ok=True)
    flat.write_text(compiled.render("flat-modelica"), encoding="utf-8")
    return {
        "structure": {"n_states": s.n_states, "n_algebraic": s.n_algebraic,
                      "n_equations": s.n_equations, "n_unknowns": s.n_unknowns,
                      "is_balanced": s.is_balanced},
        "parameters": {p.name: {"unit": p.unit, "description": p.description, "value": p.value}
                       for p in compiled.parameters},
        "inputs": list(compiled.inputs.names),
        "outputs": list(compiled.outputs.names),
        "states": list(compiled.states.names),
    }


def _explicit(ca, eq):
    """(name, value) if the residual eq is v, v - expr or v + expr for a variable v."""
    if eq.is_symbolic():
        return eq.name(), ca.MX(0)
    if eq.n_dep() == 2 and eq.dep(0).is_symbolic():
        if eq.is_op(ca.OP_SUB):
            return eq.dep(0).name(), eq.dep(1)
        if eq.is_op(ca.OP_ADD):
            return eq.dep(0).name(), -eq.dep(1)
    return None, None


def _pymoca(flat: Path, points: list[dict], algebraics: list[str]) -> list[dict]:
    import casadi as ca
    import numpy as np
    if not hasattr(ca.MX, "__div__"):
        ca.MX.__div__ = ca.MX.__truediv__
    from pymoca.backends.casadi.api import transfer_model

    model = transfer_model(str(flat.parent), flat.stem, {
        "cache": False, "replace_parameter_expressions": True,
        "replace_constant_expressions": True})
    states = [s.symbol for s in model.states]
    derivatives = [s.symbol for s in model.der_states]
    alg = [s.symbol for s in model.alg_states]
    inputs = [s.symbol for s in model.inputs]
    parameters = [s.symbol for s in model.parameters]
    unknowns = derivatives + alg
    w = ca.vertcat(*unknowns)
    known = ca.vertcat(*states, *inputs, *parameters)
    if len(model.equations) != len(unknowns):
        raise SystemExit(f"pymoca: {len(model.equations)} equations, {len(unknowns)} unknowns")
    residual = ca.Function("F", [w, known], [ca.vertcat(*model.equations)])
    definitions, count = {}, {}
    for eq in model.equations:
        name, value = _explicit(ca, eq)
        count[name] = count.get(name, 0) + 1
        definitions.setdefault(name, value)
    sweep = ca.Function("sweep", [w, known], [ca.vertcat(*[
        definitions[u.name()] if count.get(u.name()) == 1 else u for u in unknowns])])
    newton = ca.rootfinder("newton", "newton", residual, {"abstol": NEWTON_TOL, "max_iter": 50})

    state_names = [s.name() for s in states]
    alg_names = [s.name() for s in alg]
    start = np.zeros(len(unknowns))
    for i, s in enumerate(model.alg_states):
        start[len(derivatives) + i] = float(s.start) if isinstance(s.start, (int, float)) else 0.0
    defaults = {s.symbol.name(): float(s.value) for s in model.parameters}
    results = []
    for point in points:
        values = {**defaults, **point["parameters"]}
        k = np.array([point["states"][n] for n in state_names]
                     + [point["inputs"][s.name()] for s in inputs]
                     + [values[s.name()] for s in parameters])
        guess = start.copy()
        for _ in range(SWEEPS):
            new = np.array(sweep(guess, k)).ravel()
            if np.array_equal(new, guess):
                break
            guess = new
        solution = np.array(newton(guess, k)).ravel()
        results.append({
            "der": dict(zip(state_names, solution[:len(derivatives)].tolist())),
            "algebraics": {n: float(solution[len(derivatives) + alg_names.index(n)])
                           for n in algebraics},
            "residual": float(np.max(np.abs(np.array(residual(solution, k))))),
        })
    return results


def _simulate(request: dict) -> dict:
    import rumoca
    source = Path(request["model"]).read_text(encoding="utf-8") + "\n" + request["wrapper"]
    compiled = rumoca.Session().loads(source, model="Drive")
    result = compiled.simulate(request["stop"], dt=request["dt"], config=rumoca.SimConfig(
        solver="bdf", rtol=SIM_RTOL, atol=SIM_ATOL))
    return {"time": [float(t) for t in result.time],
            **{n: [float(v) for v in result[n]] for n in request["variables"]}}


def main(request_path: str, answer_path: str) -> None:
    request = json.loads(Path(request_path).read_text())
    if request["task"] == "simulate":
        Path(answer_path).write_text(json.dumps(_simulate(request)))
        return
    flat = Path(request["flat"])
    answer = _rumoca(Path(request["model"]), request["library"], flat)
    if answer["structure"]["is_balanced"] and request["points"]:
        answer["points"] = _pymoca(flat, request["points"], request["algebraics"])
    Path(answer_path).write_text(json.dumps(answer))


if __name__ == "__main__":
    main(*sys.argv[1:])
