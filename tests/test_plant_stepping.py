"""The plant's Python stepping pieces against hand computations: the fall check, the split of
an RK4 substep at the rate-limit switches and the crossing search (on steps whose crossing
times are known in closed form), a communication step by RK4 and by DOP853 written out, the
fields and the torque-mode steer torque, and the sensor's samples and state from the
generator's own draws."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmu_plant.fmu.noise import NoiseGenerator
from fmu_plant.fmu.plant import (
    ATOL,
    CROSSING_TOL,
    MAX_SWITCHES,
    RTOL,
    Inputs,
    Plant,
    Sensor,
    _crossing,
    finite_state,
    rk4_step,
    split_substep,
    substep_refusal,
)
from fmu_plant.fmu.variables import defaults


def _ramp(rate: float, log: list | None = None):
    """step(z, dt) moving the steer angle z[1] at ``rate`` (rad/s) exactly, z[0] the time;
    logs the start time of each step."""
    def step(z, dt):
        if log is not None:
            log.append(z[0])
        return [z[0] + dt, z[1] + rate * dt]
    return step


def _parabola(rate: float, curvature: float, log: list):
    """step(z, dt): z[1] + rate dt + curvature dt^2, z[0] the time; logs each dt."""
    def step(z, dt):
        log.append(dt)
        return [z[0] + dt, z[1] + rate * dt + curvature * dt * dt]
    return step


# --- the fall check --------------------------------------------------------------------------

def test_fell_is_the_lean_beyond_the_fall_angle():
    plant = Plant(defaults() | {"fall_angle": 0.5}, compiled=False)
    z = [0.5, 0.9, 0.0, 0.0, 15.0, 0.0, 0.0, 0.0]
    assert not plant.fell(z)  # |theta| = fall_angle: not fallen; the steer does not count
    assert plant.fell([-0.5000001, *z[1:]]) and plant.fell([0.51, *z[1:]])
    assert not plant.fell([-0.49, *z[1:]])


# --- split_substep and _crossing -------------------------------------------------------------

def test_a_substep_inside_one_region_is_one_step():
    log: list[float] = []
    z = split_substep(_ramp(0.2, log), [0.0, 0.0], 0.1, 0.0, 0.05)  # stays within the band
    assert log == [0.0] and z == [0.1, 0.2 * 0.1]


@pytest.mark.parametrize("rate, delta0, edge", [
    (1.0, -0.2, -0.05),   # from +1 (e > band) into the band at delta_c - band
    (-1.0, 0.2, 0.05),    # from -1 (e < -band) into the band at delta_c + band
    (1.0, 0.0, 0.05),     # from the band into -1 at delta_c + band
    (-1.0, 0.0, -0.05),   # from the band into +1 at delta_c - band
])
def test_a_substep_is_split_where_the_steer_reaches_the_band_edge(rate, delta0, edge):
    """delta_c = 0, band = 0.05 rad: the second piece starts on the edge, at t* = (edge -
    delta0) / rate, and integrates the rest of the substep."""
    log: list[float] = []
    z = split_substep(_ramp(rate, log), [0.0, delta0], 0.25, 0.0, 0.05)
    starts = list(dict.fromkeys(log))  # the start times of the pieces (and their searches)
    assert len(starts) == 2
    assert starts[1] == pytest.approx((edge - delta0) / rate, abs=1e-15)
    assert z == pytest.approx([0.25, delta0 + rate * 0.25], abs=1e-15)


def test_on_a_straight_path_the_secant_lands_on_the_crossing():
    """Regula falsi on a linear delta(t) is exact: one trial step, one step to the edge, one
    trial step over the rest."""
    log: list[float] = []
    split_substep(_ramp(1.0, log), [0.0, -0.2], 0.25, 0.0, 0.05)
    assert len(log) == 3 and log[1] == 0.0 and log[2] == pytest.approx(0.15, abs=1e-15)


def test_a_substep_ending_exactly_on_the_edge_is_one_step():
    """Dyadic numbers: delta goes from -0.5 to the edge -0.0625 exactly (band 0.0625 rad)."""
    log: list[float] = []
    z = split_substep(_ramp(1.0, log), [0.0, -0.5], 0.4375, 0.0, 0.0625)
    assert z == [0.4375, -0.0625] and log == [0.0]


def test_chattering_on_the_edge_ends_after_max_switches():
    """A path that turns back on the edge (band 0.0625 rad: rising below delta_c + band,
    falling from it) switches region at every piece: after MAX_SWITCHES pieces the rest of
    the substep is one step from where the last piece ended."""
    starts: list[tuple[float, float]] = []

    def step(z, dt):
        starts.append(tuple(z))
        return [z[0] + dt, z[1] + (1.0 if z[1] < 0.0625 else -1.0) * dt]
    z = split_substep(step, [0.0, 0.0], 0.25, 0.0, 0.0625)
    pieces = list(dict.fromkeys(starts))
    assert len(pieces) == MAX_SWITCHES + 1
    assert pieces[1] == (0.0625, 0.0625)  # the edge, reached at t = 0.0625 s exactly
    assert starts[-1] == pieces[-1] and z == step(list(pieces[-1]), 0.25 - pieces[-1][0])
    assert z[0] == pytest.approx(0.25, abs=1e-15)


def test_a_substep_through_the_whole_band_is_split_twice():
    """From +1 through the band (width 0.1 rad) into -1: pieces from 0, 0.15 and 0.25 s."""
    log: list[float] = []
    z = split_substep(_ramp(1.0, log), [0.0, -0.2], 0.3, 0.0, 0.05)
    assert list(dict.fromkeys(log)) == pytest.approx([0.0, 0.15, 0.25], abs=1e-15)
    assert z == pytest.approx([0.3, 0.1], abs=1e-15)


def test_the_crossing_of_a_convex_path_is_found_in_few_steps():
    """delta(t) = -0.1 + 0.2 t + 3 t^2 crosses 0 at t* = (-0.2 + sqrt(0.04 + 1.2)) / 6;
    Illinois converges superlinearly where plain regula falsi keeps one end fixed."""
    log: list[float] = []
    step = _parabola(0.2, 3.0, log)
    z0, dt = [0.0, -0.1], 0.5
    z1 = step(z0, dt)
    log.clear()
    tau, z = _crossing(step, z0, dt, z0[1], z1, z1[1], 0.0)
    assert tau == pytest.approx((-0.2 + math.sqrt(0.04 + 1.2)) / 6.0, abs=1e-14)
    assert abs(z[1]) < 1e-14 and z[0] == tau
    assert len(log) <= 10


def test_a_jump_across_the_edge_is_bracketed_to_crossing_tol():
    """delta jumps from -0.1 to +0.1 at t0 = 0.3 s (no root): the bracket closes on t0 from
    both sides to CROSSING_TOL, well before the 60 iterations."""
    log: list[float] = []

    def step(z, dt):
        log.append(dt)
        t = z[0] + dt
        return [t, 0.1 if t >= 0.3 else -0.1]
    z0, dt = [0.0, -0.1], 0.5
    z1 = step(z0, dt)
    log.clear()
    tau, z = _crossing(step, z0, dt, -0.1, z1, 0.1, 0.0)
    assert 0.3 <= tau <= 0.3 + CROSSING_TOL and z == [tau, 0.1]
    assert len(log) < 60


@pytest.mark.parametrize("rate, curvature", [(0.2, 3.0), (2.0, -3.0)])
def test_the_crossing_of_convex_and_concave_paths(rate, curvature):
    log: list[float] = []
    step = _parabola(rate, curvature, log)
    z0, dt = [0.0, -0.1], 0.5
    z1 = step(z0, dt)
    assert z1[1] > 0.0
    log.clear()
    tau, z = _crossing(step, z0, dt, z0[1], z1, z1[1], 0.0)
    disc = math.sqrt(rate * rate + 0.4 * curvature)
    t_star = min(t for t in ((-rate + disc) / (2 * curvature), (-rate - disc) / (2 * curvature))
                 if 0.0 < t < dt)
    assert tau == pytest.approx(t_star, abs=1e-14) and abs(z[1]) < 1e-14
    # the Illinois iteration's own count of evaluations on these two paths
    assert len(log) == (9 if curvature > 0 else 8)


def test_a_crossing_at_the_start_of_the_piece_is_bracketed_onto_the_start():
    """g0 = 0 (the piece starts on the edge): the secant stays at 0, so the bracket [0, dt]
    is halved until it is CROSSING_TOL wide."""
    step = _ramp(1.0)
    z0, dt = [0.0, 0.0], 0.5
    z1 = step(z0, dt)
    tau, z = _crossing(step, z0, dt, 0.0, z1, z1[1], 0.0)
    assert tau == 0.5 / 2**46 and z == [tau, tau]


def test_a_crossing_at_the_end_of_the_piece_is_the_end():
    log: list[float] = []
    step = _ramp(1.0, log)
    z0, z1 = [0.0, -0.5], [0.5, 0.0]
    assert _crossing(step, z0, 0.5, -0.5, z1, 0.0, 0.0) == (0.5, z1) and log == []


# --- advance: the integrators of a communication step ---------------------------------------

Z0 = [0.05, 0.02, 0.1, -0.2, 6.0, 0.0, 0.0, 0.3]


@pytest.mark.parametrize("mode", ["servo", "torque"])
def test_an_rk4_step_of_one_substep_is_rk4_step_by_hand(mode):
    """h = max_substep, the servo away from its rate limit: one RK4 step of the field, the
    ideal wheel set to its command first (mode 'servo' only).  Each side starts from the same
    pitch warm start (Newton's last bit depends on it)."""
    plant = Plant(defaults() | {"mode": mode, "integrator": "rk4", "max_substep": 0.01},
                  compiled=False)
    inputs = Inputs(steer_command=0.03, wheel_speed_command=7.0, steer_torque_input=0.2,
                    drive_torque=0.1)
    z = list(Z0)
    if mode == "servo":
        z[4] = 7.0
    bike, warm_start = plant.bike, plant.bike.last_pitch

    def from_warm_start(step):
        bike.last_pitch = warm_start
        return step()

    f = plant.field(inputs)
    assert (from_warm_start(lambda: plant.advance(0.0, 0.01, Z0, inputs))
            == from_warm_start(lambda: rk4_step(f, z, 0.01)))
    two = from_warm_start(lambda: plant.advance(0.0, 0.02, Z0, inputs))  # two substeps
    assert two == from_warm_start(lambda: rk4_step(f, rk4_step(f, z, 0.01), 0.01))


def test_a_dop853_step_is_solve_ivp_by_hand():
    """(Each with a fresh plant: the pitch solve's warm start is the plant's state.)"""
    settings = defaults() | {"integrator": "dop853"}
    inputs = Inputs(steer_command=0.03, wheel_speed_command=7.0)
    z = list(Z0)
    z[4] = 7.0
    sol = solve_ivp(Plant(settings, compiled=False).rhs, (0.5, 0.52), z, method="DOP853",
                    rtol=RTOL, atol=ATOL, args=(inputs,))
    assert Plant(settings, compiled=False).advance(0.5, 0.02, Z0, inputs) == \
        sol.y[:, -1].tolist()


def test_the_substep_limit_is_a_million_substeps():
    """A quotient h / max_substep within 1e-12 above 10^6 counts as 10^6 (allowed)."""
    assert substep_refusal(1.0, 1e-6) is None and substep_refusal(1.0 + 5e-13, 1e-6) is None
    assert substep_refusal(1.0, 1e-7) == (
        "h = 1.0 s with max_substep = 1e-07 s needs more than 1000000 RK4 substeps, the limit "
        "per communication step (max_substep >= h / 1000000)")
    assert substep_refusal(1.0 + 1e-9, 1e-6) is not None


def test_rk4_refuses_more_than_max_substeps():
    plant = Plant(defaults() | {"integrator": "rk4", "max_substep": 1e-9}, compiled=False)
    with pytest.raises(RuntimeError) as info:
        plant.advance(0.0, 0.01, Z0, Inputs())
    assert str(info.value) == substep_refusal(0.01, 1e-9)


def test_a_non_finite_state_is_refused_with_the_state():
    with pytest.raises(RuntimeError) as info:
        finite_state([0.0, math.nan])
    assert str(info.value) == "RK4 produced a non-finite state [0.0, nan]"


def test_the_plant_has_the_given_physical_parameters():
    plant = Plant(defaults() | {"m_r": 3.5, "w": 1.1}, compiled=False)
    assert plant.bike.params.m_r == 3.5 and plant.bike.params.w == 1.1


# --- vector fields, the torque-mode steer torque and the pitch warm start --------------------

def test_the_compiled_servo_field_with_a_wheel_lag():
    """With a lag (T = 1 s), phi_r_ddot = (command - phi_r_dot) / T: the compiled kernel and
    the generated Python code give the same field, bit for bit."""
    settings = defaults() | {"wheel_speed_time_constant": 1.0}
    compiled, python = Plant(settings), Plant(settings, compiled=False)
    z = [0.05, 0.02, 0.1, -0.2, 7.0, 0.0, 0.0, 0.3]
    z_dot = compiled.servo_field(z, compiled.servo(0.1), 8.0)
    assert z_dot[4] == (8.0 - 7.0) / 1.0
    assert list(z_dot) == list(python.servo_field(z, python.servo(0.1), 8.0))


def test_rhs_takes_a_list_or_an_array():
    plant = Plant(defaults(), compiled=False)
    z = [0.05, 0.02, 0.1, -0.2, 7.0, 0.0, 0.0, 0.3]
    inputs = Inputs(steer_command=0.1, wheel_speed_command=7.0)
    assert plant.rhs(0.0, z, inputs) == plant.rhs(0.0, np.array(z), inputs)



def test_torque_mode_steer_torque_is_the_applied_input():
    plant = Plant(defaults() | {"mode": "torque"}, compiled=False)
    z = [0.1, 0.05, 0.2, -0.1, 15.0, 0.0, 0.0, 0.0]
    torque = plant.steer_torque(z, Inputs(steer_torque_input=0.7, drive_torque=0.3))
    assert type(torque) is float and torque == 0.7


@pytest.mark.parametrize("tau_w", [0.0, 0.2])
def test_servo_steer_torque_leaves_the_pitch_warm_start(tau_w):
    """The generated Python servo_torque equals the compiled one bit for bit; reading it does
    not move the pitch warm start."""
    settings = defaults() | {"wheel_speed_time_constant": tau_w, "actuator_frequency": 20.0}
    python, compiled = Plant(settings, compiled=False), Plant(settings)
    z = [0.1, 0.05, 0.2, -0.1, 7.0, 0.0, 0.0, 0.0]
    inputs = Inputs(steer_command=0.1, wheel_speed_command=8.0)
    python.bike.last_pitch = compiled.bike.last_pitch = 0.125
    assert python.steer_torque(z, inputs) == compiled.steer_torque(z, inputs)
    assert python.bike.last_pitch == compiled.bike.last_pitch == 0.125


# --- the sensor ------------------------------------------------------------------------------

def test_before_the_first_draw_the_sensors_read_the_truth_and_the_drift():
    sensor = Sensor(defaults() | {"gyro_drift": 0.03, "noise_std": 0.01,
                                  "steer_noise_std": 0.004, "bias_walk_std": 0.02})
    assert sensor.theta_measured(0.2) == 0.2 + 0.03 and sensor.delta_measured(-0.1) == -0.1


def test_sensor_samples_are_the_generators_draws():
    """theta_m = theta + drift + b + std n1, delta_m = delta + steer_std n2,
    b += walk sqrt(h) n3, with n1, n2, n3 the next three normal samples of the seed."""
    settings = {"gyro_drift": 0.03, "noise_std": 0.01, "steer_noise_std": 0.004,
                "bias_walk_std": 0.02, "seed": 77}
    sensor = Sensor(defaults() | settings)
    generator = NoiseGenerator.from_seed(77)
    bias = 0.0
    for h in (0.01, 0.04, 0.0025):
        sensor.draw(h)
        n1, n2, n3 = (generator.normal() for _ in range(3))
        bias += 0.02 * math.sqrt(h) * n3
        assert sensor.bias == bias
        assert sensor.theta_measured(0.2) == 0.2 + 0.03 + bias + 0.01 * n1
        assert sensor.delta_measured(-0.1) == -0.1 + 0.004 * n2


def test_sensor_state_restores_the_draws_that_follow():
    settings = defaults() | {"noise_std": 0.01, "steer_noise_std": 0.004,
                             "bias_walk_std": 0.02, "seed": 5}
    a = Sensor(settings)
    for _ in range(3):
        a.draw(0.01)
    state = json.loads(json.dumps(a.state()))  # JSON-able
    assert set(state) == {"rng", "bias", "noise"}
    assert state["bias"] == a.bias and state["noise"] == a.noise
    assert state["rng"] == a.generator.s
    b = Sensor(defaults() | {"noise_std": 0.01, "steer_noise_std": 0.004,
                             "bias_walk_std": 0.02, "seed": 6})
    b.restore(state)
    assert (b.bias, b.noise, b.generator.s) == (a.bias, a.noise, a.generator.s)
    assert type(b.bias) is float and all(type(v) is int for v in b.generator.s)
    for _ in range(3):
        a.draw(0.01)
        b.draw(0.01)
        assert (b.theta_measured(0.1), b.delta_measured(0.1)) == (a.theta_measured(0.1),
                                                                  a.delta_measured(0.1))


def test_a_failed_dop853_step_raises_scipys_reason():
    """A steer torque of 1e200 N m drives the steer rate beyond any step DOP853 can take."""
    plant = Plant(defaults() | {"integrator": "dop853", "mode": "torque"}, compiled=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the overflow that makes it fail
        with pytest.raises(RuntimeError) as info:
            plant.advance(0.0, 0.01, Z0, Inputs(steer_torque_input=1e200))
    assert str(info.value) == "Required step size is less than spacing between numbers."
