"""Neurobot in MuJoCo against the paper's closed forms (Appendix), over random configurations."""

import numpy as np
import pytest

from spikeosc.robots import ModelError, RobotModel

N_CONFIGS = 600
LIM = np.deg2rad(30.0)


def paper_fk(q):
    q0, q1, q2 = q.T
    r = 0.35 * np.cos(q2) - 0.225 * np.sin(q1)
    return np.stack([r * np.cos(q0), r * np.sin(q0), -0.225 * np.cos(q1) - 0.35 * np.sin(q2)], axis=1)


def paper_jacobian(q):
    q0, q1, q2 = q.T
    J = np.zeros((len(q), 3, 3))
    J[:, 0, 0] = np.sin(q0) * (-0.35 * np.cos(q2) + 0.225 * np.sin(q1))
    J[:, 1, 0] = np.cos(q0) * (0.35 * np.cos(q2) - 0.225 * np.sin(q1))
    J[:, 0, 1] = -0.225 * np.cos(q0) * np.cos(q1)
    J[:, 1, 1] = -0.225 * np.cos(q1) * np.sin(q0)
    J[:, 2, 1] = 0.225 * np.sin(q1)
    J[:, 0, 2] = -0.35 * np.cos(q0) * np.sin(q2)
    J[:, 1, 2] = -0.35 * np.sin(q0) * np.sin(q2)
    J[:, 2, 2] = -0.35 * np.cos(q2)
    return J


def paper_gravity(q):
    _, q1, q2 = q.T
    return -np.stack([np.zeros_like(q1), 1.026 * np.sin(q1), 1.612 * np.cos(q2)], axis=1)


@pytest.fixture(scope="module")
def configs():
    return np.random.default_rng(7).uniform(-LIM, LIM, (N_CONFIGS, 3))


def test_transmission_map_is_the_parallelogram(neurobot):
    np.testing.assert_array_equal(neurobot.A, [[1, 0, 0], [0, 1, 0], [0, 1, 1]])
    np.testing.assert_array_equal(neurobot.Ainv, [[1, 0, 0], [0, 1, 0], [0, -1, 1]])


def test_forward_kinematics_matches_paper(neurobot, configs):
    np.testing.assert_allclose(neurobot.fk(configs), paper_fk(configs), rtol=0, atol=1e-12)


def test_jacobian_matches_paper(neurobot, configs):
    np.testing.assert_allclose(neurobot.jacobian(configs), paper_jacobian(configs), rtol=0, atol=1e-12)


def test_jacobian_is_derivative_of_fk(neurobot, configs):
    q = configs[:20]
    h = 1e-6
    num = np.stack([(neurobot.fk(q + h * e) - neurobot.fk(q - h * e)) / (2 * h) for e in np.eye(3)], axis=2)
    np.testing.assert_allclose(neurobot.jacobian(q), num, atol=1e-8)


def test_gravity_matches_paper(neurobot, configs):
    np.testing.assert_allclose(neurobot.gravity(configs), paper_gravity(configs), rtol=0, atol=1e-9)


def test_task_terms_agree_with_separate_queries(neurobot, configs):
    for q in configs[:25]:
        x, J, G = neurobot.task_terms(q)
        np.testing.assert_allclose(x, neurobot.fk(q), atol=1e-15)
        np.testing.assert_allclose(J, neurobot.jacobian(q), atol=1e-15)
        np.testing.assert_allclose(G, neurobot.gravity(q), atol=1e-12)


def test_mass_matrix_is_symmetric_positive_definite(neurobot, configs):
    M = neurobot.mass_matrix(configs[:50])
    np.testing.assert_allclose(M, np.swapaxes(M, 1, 2), atol=1e-14)
    assert np.linalg.eigvalsh(M).min() > 0.01


def test_other_mjcf_loads_with_its_own_site(tmp_path):
    xml = tmp_path / "slide.xml"
    xml.write_text(
        """<mujoco><worldbody><body name="cart"><joint name="s" type="slide" axis="1 0 0"/>
        <inertial pos="0 0 0" mass="2" diaginertia="0.1 0.1 0.1"/><site name="tip" pos="0 0 0.1"/>
        </body></worldbody><actuator><motor joint="s"/></actuator></mujoco>"""
    )
    r = RobotModel.from_file(xml)
    assert r.site == "tip" and r.n == 1
    np.testing.assert_allclose(r.fk(np.array([0.3])), [0.3, 0, 0.1])
    np.testing.assert_allclose(r.gravity(np.array([0.3])), [0.0], atol=1e-12)


def test_bad_models_give_clear_errors(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body>")
    with pytest.raises(ModelError, match="cannot parse model file"):
        RobotModel.from_file(bad)
    with pytest.raises(ModelError, match="does not exist"):
        RobotModel.from_file(tmp_path / "missing.xml")
    with pytest.raises(ModelError, match="site 'nope' not found"):
        RobotModel.from_file(RobotModel.builtin().path, site="nope")
