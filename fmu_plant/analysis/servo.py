"""The steer servo of the plant in mode 'servo', as the closed-loop theory sees it.

The plant (``fmu_plant.fmu.plant``) clips the steer command to +-travel and drives the steer
angle through a second-order servo of natural frequency wn and damping ratio zeta whose rate
is limited to +-rate_limit.  :class:`SteerServo` holds these four settings (the plant's
``actuator_frequency``, ``actuator_damping``, ``steer_rate_limit``, ``steer_travel``).
Units: rad/s, 1, rad/s, rad.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from fmukit.table import is_finite_positive, is_positive

#: field -> (the plant's setting, allowed range as text, predicate)
_FIELDS = {
    "wn": ("actuator_frequency", "finite and > 0", is_finite_positive),
    "zeta": ("actuator_damping", "finite and > 0", is_finite_positive),
    "rate_limit": ("steer_rate_limit", "> 0 (inf allowed)", is_positive),
    "travel": ("steer_travel", "> 0 (inf allowed)", is_positive),
}


@dataclass(frozen=True)
class SteerServo:
    """Settings of the steer servo (validated on construction).

    Attributes:
        wn: natural frequency (rad/s), finite and > 0.
        zeta: damping ratio (1), finite and > 0.
        rate_limit: steer rate limit (rad/s), > 0, ``inf`` for none.
        travel: the steer command is clipped to [-travel, travel] (rad), > 0, ``inf`` for none.

    Raises:
        ValueError: on construction, naming the field, its value and the allowed range.
    """

    wn: float = 50.0
    zeta: float = 1.0
    rate_limit: float = math.inf
    travel: float = 1.5

    def __post_init__(self) -> None:
        for name, (_, allowed, ok) in _FIELDS.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                # ValueError (as ControlLaw): every invalid setting raises the same exception
                raise ValueError(  # noqa: TRY004
                    f"{name} = {value!r} is not a real number; allowed: {allowed}")
            if not ok(float(value)):
                raise ValueError(f"{name} = {value!r} is out of range; allowed: {allowed}")
            object.__setattr__(self, name, float(value))

    @classmethod
    def from_settings(cls, values: Mapping[str, Any]) -> SteerServo:
        """The servo of a plant with these settings (e.g. ``fmu_plant.fmu.variables.defaults()``
        or a plant FMU's start values).  ValueError naming a missing setting."""
        missing = [setting for setting, _, _ in _FIELDS.values() if setting not in values]
        if missing:
            raise ValueError(f"the plant settings lack {', '.join(missing)}")
        return cls(**{name: values[setting] for name, (setting, _, _) in _FIELDS.items()})

    def band(self, bike) -> float:
        """Half-width (rad) of the steer error |delta_c - delta| (delta_c the command clipped to
        +-travel) beyond which the servo's reference rate ref_gain (delta_c - delta) is clipped
        at +-rate_limit (:attr:`fmu_plant.fmu.plant.Servo.band`): rate_limit / ref_gain with
        ref_gain = wn / (2 zeta) of the generated ``servo_gains``; inf without a rate limit.
        ``bike``: the :class:`~fmu_plant.model.whipple.Bicycle` whose constant pool the
        generated kernels take."""
        from fmu_plant.fmu.plant import Servo
        from fmu_plant.model.generated import whipple as gen

        ref_gain, rate_gain = gen.servo_gains(self.wn, self.zeta, bike.K)
        return Servo(0.0, ref_gain, rate_gain, self.rate_limit).band

    def settings(self) -> dict[str, float]:
        """The plant settings of this servo: {actuator_frequency, actuator_damping,
        steer_rate_limit, steer_travel}."""
        return {_FIELDS[f.name][0]: getattr(self, f.name) for f in fields(self)}


#: SteerServo(): the plant's default wn, zeta and travel, no rate limit
DEFAULT_SERVO = SteerServo()
