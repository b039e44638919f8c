"""The controller's robot model against finite differences and the projected Newton-Euler sums."""

import numpy as np
import pytest
from conftest import random_state
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable

from hosc.model.naming import FEET, LEGS
from hosc.model.robot_model import RobotModel


def _advance(q: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
    """q after moving for time t at the constant generalized velocity v (world-frame base twist)."""
    out = q.copy()
    omega = v[:3]
    angle = np.linalg.norm(omega) * t
    R0 = RotationMatrix(Quaternion(q[:4] / np.linalg.norm(q[:4])))
    if angle != 0:
        R = RotationMatrix(AngleAxis(angle, omega / np.linalg.norm(omega))) @ R0
    else:
        R = R0
    out[:4] = R.ToQuaternion().wxyz()
    out[4:7] = q[4:7] + v[3:6] * t
    out[7:] = q[7:] + v[6:] * t
    return out


def _quantities(model: RobotModel):
    """(name, position function, Jacobian function, J_dot v function) of every task point."""
    items = [
        (
            foot,
            lambda f=foot: model.CalcFootPosition(f),
            lambda f=foot: model.CalcFootJacobian(f),
            lambda f=foot: model.CalcFootJdotV(f),
        )
        for foot in FEET
    ]
    items.append(
        (
            "base",
            lambda: model.CalcBasePose().translation(),
            model.CalcBasePositionJacobian,
            model.CalcBasePositionJdotV,
        )
    )
    items.append(("com", model.CalcCenterOfMass, model.CalcCenterOfMassJacobian, model.CalcCenterOfMassJdotV))
    return items


@pytest.mark.parametrize("seed", range(3))
def test_jacobians_and_jdot_v_match_finite_differences(robot_model, stand_positions, seed):
    rng = np.random.default_rng(seed)
    q, v = random_state(rng, stand_positions)
    h = 1e-6
    for name, position, jacobian, jdot_v in _quantities(robot_model):
        robot_model.SetState(q, v)
        J, Jdv = jacobian(), jdot_v()
        robot_model.SetState(_advance(q, v, h), v)
        p_plus, Jv_plus = position(), jacobian() @ v
        robot_model.SetState(_advance(q, v, -h), v)
        p_minus, Jv_minus = position(), jacobian() @ v
        np.testing.assert_allclose(J @ v, (p_plus - p_minus) / (2 * h), atol=1e-6, err_msg=name)
        np.testing.assert_allclose(Jdv, (Jv_plus - Jv_minus) / (2 * h), atol=1e-5, err_msg=name)


def test_base_orientation_jacobian_gives_the_world_angular_velocity(robot_model, stand_positions):
    rng = np.random.default_rng(7)
    q, v = random_state(rng, stand_positions)
    h = 1e-6
    robot_model.SetState(q, v)
    J = robot_model.CalcBaseOrientationJacobian()
    robot_model.SetState(_advance(q, v, h), v)
    R_plus = robot_model.CalcBasePose().rotation()
    robot_model.SetState(_advance(q, v, -h), v)
    R_minus = robot_model.CalcBasePose().rotation()
    delta = AngleAxis((R_plus @ R_minus.inverse()).matrix())
    np.testing.assert_allclose(J @ v, delta.axis() * delta.angle() / (2 * h), atol=1e-6)


def _newton_euler_sums(model: RobotModel):
    """M, b, g from the projected Newton-Euler equations over all bodies (Hutter 2012, Eqs. 15-17)."""
    plant, context, world = model.plant, model.context, model.world_frame
    v = model.v()
    gravity = plant.gravity_field().gravity_vector()
    M = np.zeros((model.nv, model.nv))
    b = np.zeros(model.nv)
    g = np.zeros(model.nv)
    kV = JacobianWrtVariable.kV
    for index in plant.GetBodyIndices(model.model_instance):
        body = plant.get_body(index)
        inertia = body.CalcSpatialInertiaInBodyFrame(context)
        m = inertia.get_mass()
        p_BoBcm = inertia.get_com()
        R_WB = body.EvalPoseInWorld(context).rotation().matrix()
        I_Bcm_B = inertia.Shift(p_BoBcm).CalcRotationalInertia().CopyToFullMatrix3()
        theta = R_WB @ I_Bcm_B @ R_WB.T
        frame = body.body_frame()
        J_S = plant.CalcJacobianTranslationalVelocity(context, kV, frame, p_BoBcm, world, world)
        J_R = plant.CalcJacobianSpatialVelocity(context, kV, frame, p_BoBcm, world, world)[:3]
        Jdv_S = plant.CalcBiasTranslationalAcceleration(context, kV, frame, p_BoBcm, world, world).ravel()
        Jdv_R = plant.CalcBiasSpatialAcceleration(context, kV, frame, p_BoBcm, world, world).rotational()
        Omega = J_R @ v
        M += J_S.T @ (m * J_S) + J_R.T @ theta @ J_R
        b += J_S.T @ (m * Jdv_S) + J_R.T @ (theta @ Jdv_R + np.cross(Omega, theta @ Omega))
        g += -J_S.T @ (m * gravity)
    return M, b, g


@pytest.mark.parametrize("seed", range(3))
def test_mass_matrix_coriolis_and_gravity_match_projected_newton_euler(robot_model, stand_positions, seed):
    rng = np.random.default_rng(100 + seed)
    q, v = random_state(rng, stand_positions)
    robot_model.SetState(q, v)
    M, b, g = _newton_euler_sums(robot_model)
    np.testing.assert_allclose(robot_model.CalcMassMatrix(), M, atol=1e-9)
    np.testing.assert_allclose(robot_model.CalcCoriolisTerm(), b, atol=1e-9)
    np.testing.assert_allclose(robot_model.CalcGravityTerm(), g, atol=1e-9)


def test_gravity_term_has_the_sign_of_equation_1(robot_model, stand_positions):
    # On the left-hand side of Eq. (1) gravity appears as +m g on the base's vertical row.
    robot_model.SetState(stand_positions, np.zeros(18))
    g = robot_model.CalcGravityTerm()
    assert g[5] == pytest.approx(robot_model.total_mass() * 9.81, rel=1e-9)


def test_masses_are_those_of_the_paper(robot_model):
    plant = robot_model.plant
    # Paper, Sec. II: 13.2 kg main body, 2.4 kg per leg; 23 kg total is 22.8 kg to two digits.
    assert plant.GetBodyByName("base").default_mass() == pytest.approx(13.2)
    for leg in LEGS:
        leg_mass = sum(plant.GetBodyByName(f"{leg}_{part}").default_mass() for part in ("HIP", "THIGH", "SHANK"))
        assert leg_mass == pytest.approx(2.4)
    assert round(robot_model.total_mass()) == 23
    # Most of a leg's mass sits in the hip assembly next to the body.
    assert plant.GetBodyByName("LF_HIP").default_mass() > 0.6 * 2.4


def test_model_mass_scale_changes_only_the_main_body():
    heavy = RobotModel(mass_scale=1.1)
    assert heavy.total_mass() == pytest.approx(22.8 + 0.1 * 13.2)


def test_model_mass_scale_out_of_range_is_rejected():
    with pytest.raises(
        ValueError,
        match=r"mass_scale=3\.0 is out of range; allowed: 0\.5 <= "
        r"mass_scale <= 2\.0",
    ):
        RobotModel(mass_scale=3.0)


def test_support_jacobian_stacks_the_feet_in_order(robot_model, stand_positions):
    robot_model.SetState(stand_positions, np.zeros(18))
    J = robot_model.CalcSupportJacobian(("RH_FOOT", "LF_FOOT"))
    np.testing.assert_array_equal(J[:3], robot_model.CalcFootJacobian("RH_FOOT"))
    np.testing.assert_array_equal(J[3:], robot_model.CalcFootJacobian("LF_FOOT"))
    assert robot_model.CalcSupportJacobian(()).shape == (0, 18)


def test_joint_limits_and_efforts_are_read_from_the_robot_file(robot_model):
    assert robot_model.effort_limit.shape == (12,)
    assert np.all(robot_model.effort_limit == pytest.approx(19.0))
    assert np.all(robot_model.joint_position_lower < robot_model.joint_position_upper)


def test_each_cylindrical_links_inertia_is_symmetric_about_the_axis_it_is_drawn_along():
    import xml.etree.ElementTree as ET
    from pathlib import Path

    from pydrake.math import RollPitchYaw

    root = ET.parse(Path(__file__).resolve().parents[2] / "models" / "starleth" / "starleth.urdf").getroot()
    checked = 0
    for link in root.iter("link"):
        visual = link.find("visual")
        if visual is None or visual.find("geometry/cylinder") is None:
            continue
        origin = visual.find("origin")
        rpy = [float(x) for x in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
        axis = RollPitchYaw(rpy).ToRotationMatrix().matrix()[:, 2]
        along = int(np.argmax(np.abs(axis)))
        assert abs(axis[along]) == pytest.approx(1.0, abs=1e-5), link.get("name")
        inertia = link.find("inertial/inertia")
        moments = [float(inertia.get(name)) for name in ("ixx", "iyy", "izz")]
        across = [moments[k] for k in range(3) if k != along]
        # A solid cylinder: equal moments about the two axes across it, another about its own.
        assert across[0] == pytest.approx(across[1], rel=1e-6), link.get("name")
        assert abs(moments[along] - across[0]) > 1e-3 * across[0], link.get("name")
        checked += 1
    assert checked == 8  # hips and shanks
