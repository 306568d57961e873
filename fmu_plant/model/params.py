"""Physical parameters of the Whipple bicycle model: dataclass, validation, files, built-in sets.

Conventions (SI units): x forward from the rear-wheel contact point, y left, z UP from the
ground, all in the upright reference configuration. The saddle (rear frame including the rider)
inertia is about its mass centre in axes parallel to the ground axes. The head (front frame:
handlebar and fork) inertia is about its mass centre in head-fixed axes: z along the steering
axis (pointing up, tilted back by ``lambda``), x perpendicular to it pointing forward-up, y left.
Wheel inertias are diag(I_xx, I_yy, I_xx) with y the spin axis.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import MappingProxyType

import numpy as np

from fmukit.errors import BikefmuError

#: relative tolerance of the triangle inequality on principal moments of inertia
TRIANGLE_RTOL = 1e-12


class ParameterError(BikefmuError, ValueError):
    """An invalid parameter value, an unknown or missing key, or an unreadable parameter set."""


def _p(unit: str, doc: str, key: str | None = None) -> dict[str, str | None]:
    return {"unit": unit, "doc": doc, "key": key}


@dataclass(frozen=True)
class BicycleParameters:
    """The 25 physical parameters of the Whipple bicycle plus gravity (SI units).

    Values are coerced to ``float`` and validated on construction (:meth:`validate`).
    """

    w: float = field(metadata=_p("m", "wheelbase"))
    c: float = field(metadata=_p("m", "trail (may be negative)"))
    lambda_: float = field(metadata=_p("rad", "steer-axis tilt from vertical", key="lambda"))
    R_r: float = field(metadata=_p("m", "rear wheel radius"))
    m_r: float = field(metadata=_p("kg", "rear wheel mass"))
    I_r_xx: float = field(metadata=_p("kg m^2", "rear wheel diametral inertia"))
    I_r_yy: float = field(metadata=_p("kg m^2", "rear wheel spin inertia"))
    x_s: float = field(metadata=_p("m", "saddle (rear frame + rider) mass centre, forward"))
    z_s: float = field(metadata=_p("m", "saddle mass centre, height above ground"))
    m_s: float = field(metadata=_p("kg", "saddle mass"))
    I_s_xx: float = field(metadata=_p("kg m^2", "saddle inertia xx, ground-parallel axes"))
    I_s_yy: float = field(metadata=_p("kg m^2", "saddle inertia yy, ground-parallel axes"))
    I_s_zz: float = field(metadata=_p("kg m^2", "saddle inertia zz, ground-parallel axes"))
    I_s_xz: float = field(metadata=_p("kg m^2", "saddle inertia xz, ground-parallel axes"))
    x_h: float = field(metadata=_p("m", "head (handlebar + fork) mass centre, forward"))
    z_h: float = field(metadata=_p("m", "head mass centre, height above ground"))
    m_h: float = field(metadata=_p("kg", "head mass"))
    I_h_xx: float = field(metadata=_p("kg m^2", "head inertia xx, head axes"))
    I_h_yy: float = field(metadata=_p("kg m^2", "head inertia yy, head axes"))
    I_h_zz: float = field(metadata=_p("kg m^2", "head inertia zz (about steering axis)"))
    I_h_xz: float = field(metadata=_p("kg m^2", "head inertia xz, head axes"))
    R_f: float = field(metadata=_p("m", "front wheel radius"))
    m_f: float = field(metadata=_p("kg", "front wheel mass"))
    I_f_xx: float = field(metadata=_p("kg m^2", "front wheel diametral inertia"))
    I_f_yy: float = field(metadata=_p("kg m^2", "front wheel spin inertia"))
    g: float = field(default=9.81, metadata=_p("m/s^2", "gravitational acceleration"))

    def __post_init__(self) -> None:
        for info in FIELD_INFO:
            value = getattr(self, info.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ParameterError(f"{info.key} = {value!r} is not a real number")
            try:
                object.__setattr__(self, info.name, float(value))
            except OverflowError:
                raise ParameterError(f"{info.key} = an integer of {len(str(abs(value)))} digits "
                                     "is out of range: too large for a floating-point "
                                     "number") from None
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ParameterError` naming the first field that is out of range."""
        values = self.to_dict()
        for key, value in values.items():
            if not math.isfinite(value):
                raise _out_of_range(key, value, "must be finite")
        for key in POSITIVE_KEYS:
            if values[key] <= 0.0:
                raise _out_of_range(key, values[key], "must be > 0")
        if abs(values["lambda"]) >= math.pi / 2:
            raise _out_of_range(
                "lambda", values["lambda"], f"must satisfy |lambda| < pi/2 = {math.pi / 2:.6g}"
            )
        for key in ("z_s", "z_h"):
            if values[key] <= 0.0:
                raise _out_of_range(key, values[key], "must be > 0 (mass centre above the ground)")
        for body in ("s", "h"):
            _check_frame_inertia(values, body)
        for wheel in ("r", "f"):
            _check_wheel_inertia(values, wheel)

    def to_dict(self) -> dict[str, float]:
        """Parameters keyed by their file keys ("lambda" for ``lambda_``), in field order."""
        return {info.key: getattr(self, info.name) for info in FIELD_INFO}

    @classmethod
    def from_dict(cls, d: Mapping[str, object]) -> BicycleParameters:
        """Build from file keys; unknown or missing keys are errors, ``g`` defaults to 9.81 m/s^2."""
        if not isinstance(d, Mapping):
            raise ParameterError(
                f"a parameter set must be a table of key = number, got {type(d).__name__}"
            )
        names = {info.key: info.name for info in FIELD_INFO}
        unknown = [str(k) for k in d if k not in names]
        if unknown:
            raise ParameterError(f"unknown parameter key(s): {', '.join(unknown)}")
        missing = [k for k in names if k not in d and k != "g"]
        if missing:
            raise ParameterError(f"missing parameter key(s): {', '.join(missing)}")
        return cls(**{names[k]: v for k, v in d.items()})


@dataclass(frozen=True)
class FieldInfo:
    """Description of one parameter: attribute name, file key, SI unit and meaning."""

    name: str
    key: str
    unit: str
    doc: str


FIELD_INFO: tuple[FieldInfo, ...] = tuple(
    FieldInfo(f.name, f.metadata["key"] or f.name, f.metadata["unit"], f.metadata["doc"])
    for f in fields(BicycleParameters)
)
_UNITS = {info.key: info.unit for info in FIELD_INFO}
#: the file keys whose values must be > 0
POSITIVE_KEYS = (
    "w", "R_r", "m_r", "I_r_xx", "I_r_yy",
    "m_s", "I_s_xx", "I_s_yy", "I_s_zz",
    "m_h", "I_h_xx", "I_h_yy", "I_h_zz",
    "R_f", "m_f", "I_f_xx", "I_f_yy", "g",
)  # fmt: skip


def _out_of_range(key: str, value: float, rule: str) -> ParameterError:
    return ParameterError(f"{key} = {value!r} {_UNITS[key]} is out of range: {rule}")


def _check_frame_inertia(v: Mapping[str, float], body: str) -> None:
    """Positive definiteness and triangle inequality of [[Ixx,0,Ixz],[0,Iyy,0],[Ixz,0,Izz]]."""
    kxx, kyy, kzz, kxz = (f"I_{body}_{ax}" for ax in ("xx", "yy", "zz", "xz"))
    ixx, iyy, izz, ixz = v[kxx], v[kyy], v[kzz], v[kxz]
    tol = TRIANGLE_RTOL * (ixx + iyy + izz)
    # Diagonal entries are already > 0, so positive definite <=> Ixz^2 < Ixx Izz.
    if ixz * ixz >= ixx * izz:
        limit = math.sqrt(ixx * izz)
        raise _out_of_range(
            kxz, ixz, f"must satisfy |{kxz}| < sqrt({kxx}*{kzz}) = {limit:.6g} (positive definite)"
        )
    # Principal moments: Iyy and the two of the xz block, whose sum is Ixx + Izz.
    if iyy > ixx + izz + tol:
        raise _out_of_range(
            kyy, iyy, f"must be <= {kxx} + {kzz} = {ixx + izz:.6g} (triangle inequality)"
        )
    if math.hypot(ixx - izz, 2.0 * ixz) > iyy + tol:
        if abs(ixx - izz) > iyy + tol:
            raise _out_of_range(
                kyy, iyy, f"must be >= |{kxx} - {kzz}| = {abs(ixx - izz):.6g} (triangle inequality)"
            )
        limit = 0.5 * math.sqrt(max(iyy * iyy - (ixx - izz) ** 2, 0.0))
        raise _out_of_range(kxz, ixz, f"must satisfy |{kxz}| <= {limit:.6g} (triangle inequality)")


def _check_wheel_inertia(v: Mapping[str, float], wheel: str) -> None:
    """Triangle inequality of diag(Ixx, Iyy, Ixx): Iyy <= 2 Ixx."""
    kxx, kyy = f"I_{wheel}_xx", f"I_{wheel}_yy"
    ixx, iyy = v[kxx], v[kyy]
    if iyy > 2.0 * ixx * (1.0 + TRIANGLE_RTOL):
        raise _out_of_range(kyy, iyy, f"must be <= 2*{kxx} = {2.0 * ixx:.6g} (triangle inequality)")


def _steer_axes(lam: float) -> np.ndarray:
    """Columns e_x, e_y, e_z of the head frame in ground-parallel z-up coordinates."""
    cl, sl = math.cos(lam), math.sin(lam)
    return np.array([[cl, 0.0, -sl], [0.0, 1.0, 0.0], [sl, 0.0, cl]])


def head_inertia_ground_axes(params: BicycleParameters) -> np.ndarray:
    """Head inertia (kg m^2) about its mass centre in ground-parallel z-up axes, 3x3."""
    i_head = np.array([
        [params.I_h_xx, 0.0, params.I_h_xz],
        [0.0, params.I_h_yy, 0.0],
        [params.I_h_xz, 0.0, params.I_h_zz],
    ])  # fmt: skip
    rot = _steer_axes(params.lambda_)
    return rot @ i_head @ rot.T


def from_meijaard(p: Mapping[str, float]) -> BicycleParameters:
    """Convert a parameter set in the Meijaard et al. (2007) z-down convention and names.

    Heights and xz products change sign (z down -> z up); the head inertia is then rotated
    from ground-parallel axes into the head frame, I_E = R^T I R.
    """
    i_head_up = np.array([
        [p["IHxx"], 0.0, -p["IHxz"]],
        [0.0, p["IHyy"], 0.0],
        [-p["IHxz"], 0.0, p["IHzz"]],
    ])  # fmt: skip
    rot = _steer_axes(p["lambda"])
    i_head = rot.T @ i_head_up @ rot
    return BicycleParameters(
        w=p["w"], c=p["c"], lambda_=p["lambda"],
        R_r=p["rR"], m_r=p["mR"], I_r_xx=p["IRxx"], I_r_yy=p["IRyy"],
        x_s=p["xB"], z_s=-p["zB"], m_s=p["mB"],
        I_s_xx=p["IBxx"], I_s_yy=p["IByy"], I_s_zz=p["IBzz"], I_s_xz=-p["IBxz"],
        x_h=p["xH"], z_h=-p["zH"], m_h=p["mH"],
        I_h_xx=float(i_head[0, 0]), I_h_yy=float(i_head[1, 1]),
        I_h_zz=float(i_head[2, 2]), I_h_xz=float(i_head[0, 2]),
        R_f=p["rF"], m_f=p["mF"], I_f_xx=p["IFxx"], I_f_yy=p["IFyy"],
        g=p["g"],
    )  # fmt: skip


# J. P. Meijaard, J. M. Papadopoulos, A. Ruina, A. L. Schwab, "Linearized dynamics equations for
# the balance and steer of a bicycle: a benchmark and review", Proc. R. Soc. A 463 (2007)
# 1955-1982, doi:10.1098/rspa.2007.1857, Table 1. Their convention: z down, y right; inertias
# about each mass centre in ground-parallel axes; IRzz = IRxx, IFzz = IFxx.
_MEIJAARD_2007 = MappingProxyType({
    "w": 1.02, "c": 0.08, "lambda": math.pi / 10, "g": 9.81,
    "rR": 0.3, "mR": 2.0, "IRxx": 0.0603, "IRyy": 0.12,
    "xB": 0.3, "zB": -0.9, "mB": 85.0,
    "IBxx": 9.2, "IByy": 11.0, "IBzz": 2.8, "IBxz": 2.4,
    "xH": 0.9, "zH": -0.7, "mH": 4.0,
    "IHxx": 0.05892, "IHyy": 0.06, "IHzz": 0.00708, "IHxz": -0.00756,
    "rF": 0.35, "mF": 3.0, "IFxx": 0.1405, "IFyy": 0.28,
})  # fmt: skip


def paper() -> BicycleParameters:
    """The project's default bicycle (19.3 kg, 0.26 m wheels, head inertia in head axes)."""
    return BicycleParameters(
        w=0.935, c=0.046, lambda_=0.175,
        R_r=0.260, m_r=1.0865, I_r_xx=0.0293, I_r_yy=0.0584,
        x_s=0.424, z_s=0.402, m_s=13.2490,
        I_s_xx=0.2513, I_s_yy=0.5147, I_s_zz=0.3320, I_s_xz=-0.1215,
        x_h=0.865, z_h=0.554, m_h=2.8315,
        I_h_xx=0.0365, I_h_yy=0.0445, I_h_zz=0.0132, I_h_xz=0.0157,
        R_f=0.260, m_f=1.0865, I_f_xx=0.0293, I_f_yy=0.0584,
        g=9.81,
    )  # fmt: skip


def benchmark() -> BicycleParameters:
    """The Meijaard et al. (2007) benchmark bicycle converted to this project's convention."""
    return from_meijaard(_MEIJAARD_2007)


BUILTIN_SETS: Mapping[str, Callable[[], BicycleParameters]] = MappingProxyType(
    {"paper": paper, "benchmark": benchmark}
)


def read_table(path: str | os.PathLike[str], kind: str = "parameter") -> dict:
    """The top-level table of a ``.toml`` or ``.json`` file (ParameterError if unreadable)."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".toml":
            with path.open("rb") as fh:
                return tomllib.load(fh)
        if suffix == ".json":
            return json.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        raise ParameterError(f"invalid {suffix[1:].upper()}: {err}") from err
    except UnicodeDecodeError as err:
        raise ParameterError(f"not UTF-8 text (byte {err.start}: {err.reason})") from None
    raise ParameterError(f"unsupported {kind} file type {suffix!r}: expected .toml or .json")


def load(path: str | os.PathLike[str]) -> BicycleParameters:
    """Read a parameter set from a flat ``.toml`` or ``.json`` file of file keys."""
    return BicycleParameters.from_dict(read_table(path))


def save(params: BicycleParameters, path: str | os.PathLike[str]) -> None:
    """Write a parameter set to a ``.toml`` or ``.json`` file (floats round-trip exactly)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        import tomli_w  # writing TOML only: the copy bundled into the plant FMU never does

        text = tomli_w.dumps(params.to_dict())
    elif suffix == ".json":
        text = json.dumps(params.to_dict(), indent=2) + "\n"
    else:
        raise ParameterError(f"unsupported parameter file type {suffix!r}: expected .toml or .json")
    path.write_text(text, encoding="utf-8")


def get_parameters(spec: str | os.PathLike[str] = "paper") -> BicycleParameters:
    """A built-in set by name ("paper", the default, or "benchmark") or a set loaded from a file."""
    if isinstance(spec, str) and spec in BUILTIN_SETS:
        return BUILTIN_SETS[spec]()
    path = Path(spec)
    if path.is_file():
        return load(path)
    if path.suffix.lower() in (".toml", ".json"):
        raise ParameterError(f"parameter file not found: {path}")
    names = ", ".join(repr(name) for name in BUILTIN_SETS)
    raise ParameterError(
        f"unknown parameter set {str(spec)!r}: expected {names} or a .toml/.json file"
    )
