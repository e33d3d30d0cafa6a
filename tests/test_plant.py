"""The plant: exact gravity compensation on the ideal plant, and each non-ideality doing its job."""

import numpy as np
import pytest

from spikeosc.sim.plant import Plant, PlantConfig, motor_response as _motor_response

LIM = np.deg2rad(30.0)


def hold(plant, q0, seconds):
    """Apply only gravity compensation at the measured pose (f* = 0) for `seconds`."""
    robot = plant.robot
    meas = plant.reset(q0)
    for _ in range(int(round(seconds / plant.config.control_period))):
        meas = plant.step(robot.gravity(meas.q))
    return robot.fk(plant.q[0]), robot.fk(q0)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_ideal_plant_holds_any_pose_with_gravity_compensation(neurobot, seed):
    q0 = np.random.default_rng(seed).uniform(-LIM, LIM, 3)
    x_end, x_start = hold(Plant(neurobot, ideal=True), q0, 5.0)
    assert np.linalg.norm(x_end - x_start) < 1e-4


def test_without_compensation_the_arm_falls(neurobot):
    plant = Plant(neurobot, ideal=True)
    q0 = np.array([0.0, 0.3, 0.3])
    plant.reset(q0)
    for _ in range(200):
        plant.step(np.zeros(3))
    assert np.linalg.norm(neurobot.fk(plant.q[0]) - neurobot.fk(q0)) > 0.01


def test_encoder_quantization_and_velocity_estimate(neurobot):
    plant = Plant(neurobot, PlantConfig())
    res = 2 * np.pi / 4096
    meas = plant.reset(np.array([0.1234, -0.2, 0.05]))
    np.testing.assert_allclose(meas.q / res, np.round(meas.q / res), atol=1e-9)
    # Drive q0 at a steady speed with a large torque and check the estimate tracks the true rate.
    for _ in range(400):
        meas = plant.step(neurobot.gravity(meas.q) + np.array([0.6, 0, 0]))
    true = plant.qdot[0, 0]
    assert abs(meas.qdot[0, 0] - true) < 0.15 * abs(true) + 0.05
    np.testing.assert_allclose(meas.q / res, np.round(meas.q / res), atol=1e-9)


def test_motor_response_is_linear_above_threshold_and_attenuated_below():
    tau = np.array([-1.0, -0.2, -0.1, 0.0, 0.05, 0.1, 0.2, 0.5])
    out = _motor_response(tau, 0.2)
    np.testing.assert_allclose(out[[0, 1, 6, 7]], tau[[0, 1, 6, 7]])
    assert np.all(np.abs(out[2:6]) <= np.abs(tau[2:6]))
    assert abs(out[5]) < 0.1 and out[3] == 0.0
    fine = np.linspace(-0.5, 0.5, 2001)
    assert np.all(np.diff(_motor_response(fine, 0.2)) >= 0)


def test_friction_holds_against_small_torques_and_is_direction_dependent(neurobot):
    cfg = PlantConfig(motor_nonlinearity_on=False, quantize_on=False)
    plant = Plant(neurobot, cfg)
    q0 = np.zeros(3)
    plant.reset(q0)
    # 30 mN m on q0 is below the static friction (mean 40 mN m): the base must not turn.
    for _ in range(500):
        plant.step(neurobot.gravity(plant.q) + np.array([0.03, 0, 0]))
    assert abs(plant.q[0, 0]) < 1e-3

    def spin(sign):
        plant.reset(q0)
        for _ in range(300):
            plant.step(neurobot.gravity(plant.q) + np.array([sign * 0.3, 0, 0]))
        return abs(plant.q[0, 0])

    # F+ = 45 mN m, F- = 35 mN m on q0: the same torque turns it further in the negative sense.
    assert spin(-1) > spin(+1) * 1.01


def test_torque_limit(neurobot):
    plant = Plant(neurobot, PlantConfig())
    np.testing.assert_allclose(plant.delivered_torque(np.array([[9.0, -9.0, 1.0]])), [[4.0, -4.0, 1.0]])


def test_plant_rejects_nan_torque(neurobot):
    plant = Plant(neurobot, ideal=True)
    plant.reset(np.zeros(3))
    with pytest.raises(ValueError, match="non-finite torque"):
        plant.step(np.array([0.0, np.nan, 0.0]))


def test_bad_config_rejected(neurobot):
    with pytest.raises(ValueError, match="whole multiple"):
        Plant(neurobot, PlantConfig(physics_dt=0.0007))
