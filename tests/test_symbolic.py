"""The symbolic model derived from the MJCF agrees with MuJoCo, and its numbers come from the file."""

from pathlib import Path

import mujoco
import numpy as np
import pytest
import sympy as sp

from spikeosc.robots.model import RobotModel, builtin_path
from spikeosc.symbolic import derive, task_force_law

FIXTURES = Path(__file__).parent / "fixtures"
ROBOTS = ["neurobot", "planar2", "arm4_offset_wrist"]


def load(name: str) -> RobotModel:
    if name == "neurobot":
        return RobotModel.builtin("neurobot")
    return RobotModel.from_file(FIXTURES / f"{name}.xml")


@pytest.fixture(scope="module", params=ROBOTS)
def derived(request):
    robot = load(request.param)
    return robot, derive(robot)


def test_kinematics_and_gravity_match_mujoco(derived):
    robot, sym = derived
    rng = np.random.default_rng(7)
    x_fn, J_fn, g_fn = sym.lambdify(sym.x), sym.lambdify(sym.J), sym.lambdify(sym.gravity)
    for q in rng.uniform(-np.pi, np.pi, size=(25, robot.n)):
        np.testing.assert_allclose(x_fn(q).ravel(), robot.fk(q), rtol=0, atol=1e-9)
        np.testing.assert_allclose(J_fn(q), robot.jacobian(q), rtol=0, atol=1e-9)
        np.testing.assert_allclose(g_fn(q).ravel(), robot.gravity(q), rtol=0, atol=1e-9)


def test_gravity_is_not_trivial_for_the_test_arms(derived):
    robot, sym = derived
    q = np.full(robot.n, 0.3)
    assert np.count_nonzero(np.abs(robot.gravity(q)) > 1e-3) >= 2
    assert sym.gravity.free_symbols


def test_control_law_is_jacobian_transpose_force_plus_gravity(derived):
    robot, sym = derived
    law = task_force_law(sym)
    assert [s.name for s in law.inputs] == robot.coord_names + ["f0", "f1", "f2"]
    assert law.outputs == tuple(f"tau{i}" for i in range(robot.n))
    fn = sp.lambdify(law.inputs, list(law.exprs))
    rng = np.random.default_rng(8)
    for _ in range(10):
        q, f = rng.uniform(-np.pi, np.pi, robot.n), rng.uniform(-5.5, 5.5, 3)
        want = robot.jacobian(q).T @ f + robot.gravity(q)
        np.testing.assert_allclose(fn(*q, *f), want, rtol=0, atol=1e-9)


def test_neurobot_law_has_the_papers_closed_form():
    sym = derive(RobotModel.builtin("neurobot"))
    q0, q1, q2 = sym.q
    x = sp.expand(sym.x)
    r = 0.35 * sp.cos(q2) - 0.225 * sp.sin(q1)
    expected = sp.Matrix([r * sp.cos(q0), r * sp.sin(q0), -0.225 * sp.cos(q1) - 0.35 * sp.sin(q2)])
    for entry in sp.expand(x - expected):
        assert all(abs(c) < 1e-12 for c in entry.as_coefficients_dict().values())
    g = sp.expand(sym.gravity)
    assert g[0] == 0
    assert abs(g[1].coeff(sp.sin(q1)) - (-1.026)) < 1e-9 and g[1].free_symbols == {q1}
    assert abs(g[2].coeff(sp.cos(q2)) - (-1.612)) < 1e-9 and g[2].free_symbols == {q2}


def test_changing_a_link_length_changes_the_law():
    xml = builtin_path("neurobot").read_text()
    longer = xml.replace('<site name="ee" pos="0.35 0 0"', '<site name="ee" pos="0.4 0 0"')
    assert longer != xml
    robot = RobotModel(model=mujoco.MjModel.from_xml_string(longer), site="ee", name="long")
    sym = derive(robot)
    q0, q1, q2 = sym.q
    J = sp.expand(sym.J)
    assert abs(J[2, 2].coeff(sp.cos(q2)) - (-0.4)) < 1e-12
    assert abs(J[2, 1].coeff(sp.sin(q1)) - 0.225) < 1e-12


SLIDE_ARM = """
<mujoco>
  <option gravity="0 0 -9.81"/>
  <worldbody>
    <body pos="0.1 0 0.2" quat="0.9238795 0 0 0.3826834">
      <joint name="lift" type="slide" axis="0 0 1"/>
      <inertial pos="0.02 0.01 0" mass="2.0" diaginertia="0.01 0.01 0.01"/>
      <body pos="0 0.05 0">
        <joint name="tilt" type="hinge" axis="1 1 0" pos="0.01 0 0.02"/>
        <inertial pos="0.1 0.03 -0.02" mass="0.7" diaginertia="0.001 0.001 0.001"/>
        <body pos="0.2 0 0">
          <joint name="ext" type="slide" axis="1 0 0"/>
          <inertial pos="0.05 0 0.01" mass="0.4" diaginertia="0.001 0.001 0.001"/>
          <site name="tip" pos="0.1 0.02 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon><fixed name="sum"><joint joint="tilt" coef="0.5"/><joint joint="ext" coef="2"/></fixed></tendon>
  <actuator>
    <motor joint="lift"/><motor joint="tilt"/><motor tendon="sum"/>
  </actuator>
</mujoco>
"""


def test_slide_joints_oblique_axes_and_tendon_coordinates_match_mujoco():
    robot = RobotModel(model=mujoco.MjModel.from_xml_string(SLIDE_ARM), site="tip", name="slide")
    sym = derive(robot)
    rng = np.random.default_rng(9)
    x_fn, J_fn, g_fn = sym.lambdify(sym.x), sym.lambdify(sym.J), sym.lambdify(sym.gravity)
    for q in rng.uniform(-1.0, 1.0, size=(10, 3)):
        np.testing.assert_allclose(x_fn(q).ravel(), robot.fk(q), atol=1e-9)
        np.testing.assert_allclose(J_fn(q), robot.jacobian(q), atol=1e-9)
        np.testing.assert_allclose(g_fn(q).ravel(), robot.gravity(q), atol=1e-9)
