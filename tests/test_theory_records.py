"""The records at the interfaces of the closed-loop theory: the steer servo, the law's clip
in the monolithic loop, and the laws the Hopf analysis accepts."""

import math

import numpy as np
import pytest

from fmu_controller.laws import ControlLaw
from fmu_plant import SteerServo
from fmu_plant.analysis import hopf
from fmu_plant.analysis.monolithic import simulate_monolithic
from fmu_plant.fmu.variables import defaults
from fmu_plant.model.params import get_parameters
from fmu_plant.model.whipple import Bicycle


def test_servo_mirrors_the_plant_settings():
    servo = SteerServo.from_settings(defaults())
    assert servo == SteerServo(wn=50.0, zeta=1.0, rate_limit=1.047, travel=1.5)
    assert servo.settings() == {"actuator_frequency": 50.0, "actuator_damping": 1.0,
                                "steer_rate_limit": 1.047, "steer_travel": 1.5}
    assert SteerServo.from_settings(servo.settings()) == servo
    assert SteerServo() == SteerServo(50.0, 1.0, math.inf, 1.5)
    assert type(SteerServo(wn=np.int64(60)).wn) is float


@pytest.mark.parametrize(("field", "value", "allowed"), [
    ("wn", 0.0, "finite and > 0"), ("wn", math.inf, "finite and > 0"),
    ("zeta", math.nan, "finite and > 0"), ("zeta", -1.0, "finite and > 0"),
    ("rate_limit", 0.0, r"> 0 \(inf allowed\)"), ("travel", -0.1, r"> 0 \(inf allowed\)"),
])
def test_servo_rejects_out_of_range_values(field, value, allowed):
    with pytest.raises(ValueError, match=rf"^{field} = {value!r} is out of range; allowed: "
                                         rf"{allowed}$"):
        SteerServo(**{field: value})


@pytest.mark.parametrize("value", ["50", True, None])
def test_servo_rejects_non_numbers(value):
    with pytest.raises(ValueError, match=r"^wn = .* is not a real number; allowed: finite"):
        SteerServo(wn=value)


def test_servo_from_settings_names_a_missing_setting():
    settings = defaults()
    del settings["steer_travel"]
    with pytest.raises(ValueError, match="^the plant settings lack steer_travel$"):
        SteerServo.from_settings(settings)


def test_monolithic_loop_clips_to_the_law_limit_and_the_travel():
    """The law's steer_limit and the servo's travel are one clip in the loop: swapping them
    gives the same motion to the bit, and the clip is active (the free loop differs)."""
    bike = Bicycle(get_parameters("paper"))
    t = np.linspace(0.0, 2.0, 21)

    def theta(steer_limit, travel):
        law = ControlLaw(c1=-4.0, c0=0.0, omega0=7.0, steer_limit=steer_limit)
        out = simulate_monolithic(bike, law, SteerServo(travel=travel), theta0=0.05, t_end=2.0,
                                  t_eval=t)
        return out["theta"], out["delta"]

    by_law, by_servo, free = theta(0.1, 1.5), theta(1.5, 0.1), theta(1.5, 1.5)
    assert np.array_equal(by_law[0], by_servo[0])
    assert np.abs(by_law[1]).max() < 0.1 < np.abs(free[1]).max()
    assert np.abs(by_law[0] - free[0]).max() > 1e-3


@pytest.mark.parametrize(("law", "message"), [
    (ControlLaw("linear", c1=-4.0), "law = 'linear' is not allowed; allowed: 'modified'"),
    (ControlLaw("modified", c1=-4.0, eps=0.01, delta1=0.05, delta_star=0.1),
     r"delta_star = 0.1 is out of range; allowed: 0 \(the analysis is of upright running\)"),
])
def test_hopf_analysis_takes_the_modified_law_about_upright(law, message):
    bike = Bicycle(get_parameters("paper"))
    with pytest.raises(ValueError, match=message):
        hopf.second_critical_speed(bike, law)
    with pytest.raises(TypeError, match="is not a ControlLaw"):
        hopf.upright_jacobian(bike, -4.0)
