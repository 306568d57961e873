"""``bikefmu analyze <what>``: stability analysis of the servo-controlled Whipple bicycle.

Subcommands (each with ``--params paper|benchmark|FILE``, ``--json``; some with ``--plot``):

    critical-speed --c1 C1                      omega_c of upright running (c1 < 0)
    self-stable                                 weave/capsize range of the uncontrolled bicycle
    eigenvalues --omega W | --speed V           uncontrolled upright eigenvalues (--plot: vs v)
    equilibria --c0 --c1 --omega0               relative equilibria of the linear law
    equilibria --law modified --c1 --omega0 --eps --delta1 --delta-star [--delta-star-range A B]
    drift --delta-measured --theta-measured --omega0
    hopf --c1 --eps --delta1                    (fmu_plant.analysis.hopf)
    limit-cycle --c1 --omega0 --eps --delta1    (fmu_plant.analysis.hopf)
    sensitivity --c1 [--gammas FILE]            (fmu_plant.analysis.sensitivity)
    regions [--c1-range A B --omega-range A B]  upright stability regions I, II, III

With ``--json`` one JSON object is printed; otherwise a table.  Bad arguments and model errors
give exit status 2 with one line on stderr.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

import numpy as np

from cosim.cli import analyze_figures as figures
from cosim.cli.common import SUMMARIES, ArgError, reports_errors, subcommand
from fmu_controller.laws import ControlLaw
from fmu_plant.analysis import stability
from fmu_plant.model.params import get_parameters
from fmu_plant.model.whipple import Bicycle

PROG = "bikefmu analyze"


def _jsonable(x):
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return _jsonable({f.name: getattr(x, f.name) for f in dataclasses.fields(x)})
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.bool_ | bool):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating | float):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, complex | np.complexfloating):
        return [float(x.real), float(x.imag)]
    return x


def _emit_json(obj) -> int:
    print(json.dumps(_jsonable(obj)))
    return 0


def _positive(name: str, value):
    if value is None:
        raise ArgError(f"the option --{name.replace('_', '-')} is required")
    if not (math.isfinite(value) and value > 0.0):
        raise ArgError(f"--{name.replace('_', '-')} = {value} is out of range: must be > 0")
    return value


def _speed(name: str, value):
    """A rear-wheel or forward speed: finite and nonzero (negative: running backward)."""
    if value is None:
        raise ArgError(f"the option --{name.replace('_', '-')} is required")
    if not (math.isfinite(value) and value != 0.0):
        raise ArgError(f"--{name.replace('_', '-')} = {value} is out of range: must be finite "
                         "and nonzero (negative: backward running)")
    return value


def _required(args, *names):
    for name in names:
        if getattr(args, name) is None:
            raise ArgError(f"the option --{name.replace('_', '-')} is required")
        if not math.isfinite(getattr(args, name)):
            raise ArgError(f"--{name.replace('_', '-')} must be finite")


def _bike(args) -> Bicycle:
    return Bicycle(get_parameters(args.params))


def _table(rows):
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        text = f"{value:.10g}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {text}")


def _fmt_eig(eigs):
    return ", ".join(f"{re:.6g}{im:+.6g}j" if im else f"{re:.6g}" for re, im in eigs)


# -- handlers --------------------------------------------------------------------------------
def _critical_speed(args) -> int:
    _required(args, "c1")
    bike = _bike(args)
    result = stability.critical_speed(bike, args.c1)
    if args.plot:
        figures.critical_speed(result, args.c1, args.plot)
    if args.json:
        return _emit_json(_keys(result, "c1", "omega_c", "a", "b"))
    _table([("c1 (rad/rad)", float(args.c1)), ("omega_c (rad/s)", result.omega_c),
            ("a (rad^2/s^2)", result.a), ("b (rad^2/s^2)", result.b),
            ("v_c (m/s)", result.omega_c * bike.params.R_r)])
    return 0


def _self_stable(args) -> int:
    result = stability.self_stable(_bike(args))
    if args.json:
        return _emit_json(_keys(result, "omega_min", "omega_max", "v_min", "v_max"))
    _table([("omega_min (rad/s)", result.omega_min), ("omega_max (rad/s)", result.omega_max),
            ("v_min (m/s)", result.v_min), ("v_max (m/s)", result.v_max)])
    return 0


def _eigenvalues(args) -> int:
    bike = _bike(args)
    model = stability.linearise(bike)
    if args.omega is not None:
        speed = _speed("omega", args.omega) * bike.params.R_r
    elif args.speed is not None:
        speed = _speed("speed", args.speed)
    elif not args.plot:
        raise ArgError("one of the options --omega or --speed is required")
    else:
        speed = None
    if args.plot:
        figures.eigenvalues(model, args.plot)
    if speed is None:
        return 0
    eigs = [[float(e.real), float(e.imag)] for e in model.eigenvalues(speed)]
    if args.json:
        return _emit_json({"eigenvalues": eigs})
    print(f"v = {speed:.6g} m/s, omega = {speed / bike.params.R_r:.6g} rad/s")
    for re, im in eigs:
        print(f"{re:+.10f} {im:+.10f}j")
    return 0


def _equilibria(args) -> int:
    bike = _bike(args)
    if args.law == "linear":
        _required(args, "c0", "c1", "omega0")
        _speed("omega0", args.omega0)
        result = stability.equilibria(bike, args.c0, args.c1, args.omega0)
        where = f"c0 = {args.c0}, c1 = {args.c1}, omega0 = {args.omega0}"
    else:
        _required(args, "c1", "omega0", "eps", "delta1", "delta_star")
        _speed("omega0", args.omega0)
        for name in ("eps", "delta1"):
            _positive(name, getattr(args, name))
        result = stability.equilibria_modified(bike, args.c1, args.omega0, args.eps, args.delta1,
                                               args.delta_star)
        where = f"c1 = {args.c1}, omega0 = {args.omega0}, delta_star = {args.delta_star}"
        if args.plot:
            if args.delta_star_range is None:
                raise ArgError("--plot with --law modified needs --delta-star-range A B")
            _plot_modified(bike, args)
    if args.law == "linear" and args.plot:
        raise ArgError("--plot is available with --law modified --delta-star-range A B")
    if not result:
        raise ArgError(f"no equilibrium with |theta| < {stability.THETA_MAX} rad and "
                         f"|delta| < {stability.DELTA_MAX} rad at {where}")
    if args.json:
        return _emit_json({"equilibria": result})
    cols = ["theta", "c0", "delta"] if args.law == "modified" else ["theta", "delta"]
    print("  ".join(f"{c:>12}" for c in [*cols, "curvature", "radius"]) + "  stable  eigenvalues")
    for eq in result:
        radius = "inf" if eq.radius is None else f"{eq.radius:.6g}"
        values = [f"{getattr(eq, c):12.6g}" for c in cols]
        print("  ".join([*values, f"{eq.curvature:12.6g}", f"{radius:>12}"])
              + f"  {'yes' if eq.stable else 'no':>6}  {_fmt_eig(eq.eigenvalues)}")
    print("(curvature 1/m positive turning left; radius m; delta_star fixes delta)"
          if args.law == "modified" else "(curvature 1/m positive turning left; radius m)")
    return 0


def _plot_modified(bike, args):
    a, b = args.delta_star_range
    if not (math.isfinite(a) and math.isfinite(b) and a < b):
        raise ArgError("--delta-star-range A B needs finite A < B")
    rows = []
    for ds in np.linspace(a, b, 61):
        for eq in stability.equilibria_modified(bike, args.c1, args.omega0, args.eps,
                                                args.delta1, float(ds)):
            rows.append((ds, eq.theta, eq.c0, eq.curvature,
                         max(e[0] for e in eq.eigenvalues), eq.stable))
    if not rows:
        raise ArgError(f"no equilibrium for delta_star in [{a}, {b}]")
    figures.modified_equilibria(rows, args.c1, args.omega0, args.plot)


def _drift(args) -> int:
    _required(args, "delta_measured", "theta_measured", "omega0")
    _speed("omega0", args.omega0)
    result = stability.drift(_bike(args), args.delta_measured, args.theta_measured, args.omega0)
    if args.json:
        return _emit_json(_keys(result, "theta", "drift"))
    _table([("steady theta (rad)", result.theta), ("drift (rad)", result.drift)])
    return 0


def _keys(result, *keys):
    """The documented JSON keys of a result, a dict or a record (the readable table shows
    everything)."""
    if isinstance(result, dict):
        return {k: result[k] for k in keys}
    return {k: getattr(result, k) for k in keys}


def _hopf(args) -> int:
    _required(args, "c1", "eps", "delta1")
    _positive("eps", args.eps)
    _positive("delta1", args.delta1)
    from fmu_plant.analysis.hopf import hopf

    law = ControlLaw("modified", c1=args.c1, eps=args.eps, delta1=args.delta1)
    result = hopf(_bike(args), law)
    if args.json:
        return _emit_json(_keys(result, "omega_c_tilde", "frequency", "lyapunov", "supercritical"))
    _table([(k, _jsonable(v)) for k, v in dataclasses.asdict(result).items()])
    return 0


def _limit_cycle(args) -> int:
    _required(args, "c1", "omega0", "eps", "delta1")
    for name in ("omega0", "eps", "delta1"):
        _positive(name, getattr(args, name))
    from fmu_plant.analysis.hopf import limit_cycle

    law = ControlLaw("modified", c1=args.c1, omega0=args.omega0, eps=args.eps,
                     delta1=args.delta1)
    result = limit_cycle(_bike(args), law)
    if args.json:
        return _emit_json(_keys(result, "theta_amplitude", "delta_amplitude", "c0_amplitude",
                                "period"))
    _table([(k, _jsonable(v)) for k, v in dataclasses.asdict(result).items()])
    return 0


def _sensitivity(args) -> int:
    _required(args, "c1")
    from fmu_plant.analysis.sensitivity import load_gammas, sensitivity

    gammas = load_gammas(args.gammas) if args.gammas else None
    result = sensitivity(get_parameters(args.params), args.c1, gammas=gammas)
    if args.json:
        return _emit_json(_keys(result, "omega_c", "indices", "bound", "omega_c_range",
                                "independent"))
    for key, value in result.items():
        if isinstance(value, dict):
            print(f"{key}:")
            for k, v in value.items():
                print(f"  {k:<12} {_jsonable(v)}")
        else:
            print(f"{key}: {_jsonable(value)}")
    return 0


def _regions(args) -> int:
    c1a, c1b = args.c1_range
    wa, wb = args.omega_range
    if not (c1a < c1b and wa < wb):
        raise ArgError("--c1-range and --omega-range need A < B")
    n = args.points
    if n < 2:
        raise ArgError("--points must be >= 2")
    bike = _bike(args)
    result = stability.region_map(bike, np.linspace(c1a, c1b, n), np.linspace(wa, wb, n))
    region_ii = stability.region_ii(bike)
    if args.plot:
        figures.regions(bike, result, region_ii, args.plot)
    summary = {
        "c1": result.c1, "omega0": result.omega0, "region": result.region,
        "stable": result.stable, "c1_star": result.c1_star,
        "definitions": result.definitions, "summary": result.summary,
        "region_ii": region_ii,
        "stability": "stable iff D, damping = 2 (c113 + c1 c123) omega0 and stiffness = "
                     "-(P1_theta + c1 P1_delta - c1 c133_delta omega0^2) share one strict sign",
    }
    if args.json:
        return _emit_json(summary)
    print("Upright stability of the 2-D system (c0 = 0; omega0 < 0: backward running) from the")
    print(f"  linearised lean equation D theta_ddot + damping theta_dot + stiffness theta = 0; "
          f"{summary['stability']}.")
    print(f"  singular gain c1* = -m11/m12 = {result.c1_star:.6g}")
    for name, text in result.definitions.items():
        s = result.summary[name]
        where = ("none on the grid" if not s.points else
                 f"{s.points} grid points, c1 in [{s.c1_min:.4g}, {s.c1_max:.4g}], "
                 f"omega0 in [{s.omega0_min:.4g}, {s.omega0_max:.4g}] rad/s")
        print(f"  {name:<4} {text}: {where}")
    if region_ii:
        print(f"  Region II from its boundaries: c1 in ({region_ii.c1_min:.6g}, "
              f"{region_ii.c1_max:.6g}), omega0 in ({region_ii.omega0_min:.6g}, 0) rad/s")
    return 0


def add_analyze_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bikefmu analyze <what>``."""
    parser = subcommand(subparsers, "analyze", help=SUMMARIES["analyze"],
                        description="Stability analysis of the servo-controlled Whipple "
                        "bicycle (bikefmu analyze WHAT --help).")
    whats = parser.add_subparsers(dest="what", required=True, metavar="WHAT")

    def sub(name, handler, help_, plot=False):
        p = subcommand(whats, name, help=help_)
        p.add_argument("--params", default="paper", metavar="SET",
                       help="built-in set (paper, benchmark) or a .toml/.json file")
        p.add_argument("--json", action="store_true", help="print one JSON object")
        if plot:
            p.add_argument("--plot", metavar="FILE.png", help="save a figure")
        p.set_defaults(func=reports_errors(f"{PROG} {name}", computation=True)(handler),
                       plot=None)
        return p

    def num(p, *names, required=False, **kw):
        for name in names:
            p.add_argument(name, type=float, required=required, **kw)

    p = sub("critical-speed", _critical_speed, "critical speed omega_c for c1 < 0", plot=True)
    num(p, "--c1", required=True, help="steering gain (rad/rad), < 0")
    sub("self-stable", _self_stable, "self-stable speed range of the uncontrolled bicycle")
    p = sub("eigenvalues", _eigenvalues, "upright eigenvalues of the uncontrolled bicycle",
            plot=True)
    group = p.add_mutually_exclusive_group()
    group.add_argument("--omega", type=float, help="rear-wheel speed (rad/s)")
    group.add_argument("--speed", type=float, help="forward speed (m/s)")
    p = sub("equilibria", _equilibria, "relative equilibria (steady turns)", plot=True)
    p.add_argument("--law", choices=("linear", "modified"), default="linear")
    num(p, "--c0", "--c1", "--omega0", "--eps", "--delta1", "--delta-star")
    p.add_argument("--delta-star-range", type=float, nargs=2, metavar=("A", "B"))
    p = sub("drift", _drift, "lean drift from measured steer and lean")
    num(p, "--delta-measured", "--theta-measured", "--omega0")
    p = sub("hopf", _hopf, "Hopf bifurcation of the modified law")
    num(p, "--c1", "--eps", "--delta1")
    p = sub("limit-cycle", _limit_cycle, "limit cycle of the modified law")
    num(p, "--c1", "--omega0", "--eps", "--delta1")
    p = sub("sensitivity", _sensitivity, "parameter sensitivity of omega_c")
    num(p, "--c1")
    p.add_argument("--gammas", metavar="FILE", help="parameter uncertainty file")
    p = sub("regions", _regions, "stability regions I, II, III of upright running", plot=True)
    p.add_argument("--c1-range", type=float, nargs=2, default=(-30.0, 40.0), metavar=("A", "B"))
    p.add_argument("--omega-range", type=float, nargs=2, default=(-5.0, 25.0), metavar=("A", "B"),
                   help="rear-wheel speeds (rad/s; negative: backward)")
    p.add_argument("--points", type=int, default=141, help="grid points per axis (default 141)")
