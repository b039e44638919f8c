"""Support-consistent inverse dynamics: the projections of Eqs. (5)-(7) and the torques of Eq. (8)."""

import numpy as np
import pytest
from conftest import random_state

from hosc.control.inverse_dynamics import (
    PROJECTIONS,
    SolveInverseDynamics,
    SupportProjection,
)


def _contact_forces(*, M: np.ndarray, h: np.ndarray, J_s: np.ndarray, qdd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """The contact forces F_s implied by tau and qdd through Eq. (1): F_s = (J_s^T)^+ (S^T tau - (M qdd + h)).

    This is Eq. (23) with the corrected pseudo-inverse (J_s^T)^+ (errata 2); F_s is the force the feet exert
    on the ground, in the sign convention of Eq. (1).
    """
    residual = -(M @ qdd + h)
    residual[6:] += tau
    return np.linalg.lstsq(J_s.T, residual, rcond=None)[0]


SUPPORT_SETS = {
    2: ("LF_FOOT", "RH_FOOT"),
    3: ("LF_FOOT", "RF_FOOT", "RH_FOOT"),
    4: ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"),
}


def _problem(robot_model, q_nominal, seed, feet):
    """M, h = b + g, J_s and a dynamically consistent qdd: the constrained forward dynamics of a random tau."""
    rng = np.random.default_rng(seed)
    q, v = random_state(rng, q_nominal)
    q[:4] = [1, 0, 0, 0]  # keep the legs below the body, so that the support is non-degenerate
    robot_model.SetState(q, v)
    M = robot_model.CalcMassMatrix()
    h = robot_model.CalcCoriolisTerm() + robot_model.CalcGravityTerm()
    J_s = robot_model.CalcSupportJacobian(feet)
    Jdot_v = robot_model.CalcSupportJdotV(feet)
    tau = rng.normal(scale=5.0, size=12)
    n, m = M.shape[0], J_s.shape[0]
    # [M J^T; J 0] [qdd; F] = [S^T tau - h; -Jdot v]: Eq. (1) together with Eq. (2).
    kkt = np.block([[M, J_s.T], [J_s, np.zeros((m, m))]])
    rhs = np.concatenate([robot_model.S.T @ tau - h, -Jdot_v])
    qdd = np.linalg.solve(kkt, rhs)[:n]
    return M, h, J_s, qdd


@pytest.mark.parametrize("projection", PROJECTIONS)
@pytest.mark.parametrize("num_feet", [2, 3, 4])
def test_projection_annihilates_the_support_jacobian(robot_model, stand_positions, projection, num_feet):
    for seed in range(3):
        M, _, J_s, _ = _problem(robot_model, stand_positions, seed, SUPPORT_SETS[num_feet])
        P = SupportProjection(projection, M, J_s)
        np.testing.assert_allclose(P @ J_s.T, 0.0, atol=1e-9)  # Eq. (4)


@pytest.mark.parametrize("num_feet", [2, 3, 4])
def test_the_three_projections_give_the_same_torques_and_internal_force_space(robot_model, stand_positions, num_feet):
    for seed in range(5):
        M, h, J_s, qdd = _problem(robot_model, stand_positions, 10 + seed, SUPPORT_SETS[num_feet])
        results = {p: SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd, projection=p) for p in PROJECTIONS}
        reference = results["qr"]
        for projection, result in results.items():
            np.testing.assert_allclose(result.tau_m, reference.tau_m, atol=1e-8, err_msg=projection)
            assert result.N_P.shape == reference.N_P.shape
            # Same span: the orthogonal projectors onto the null spaces agree.
            np.testing.assert_allclose(
                result.N_P @ result.N_P.T, reference.N_P @ reference.N_P.T, atol=1e-8, err_msg=projection
            )


@pytest.mark.parametrize("num_feet, internal_dims", [(3, 3), (4, 6)])
def test_internal_force_space_has_3c_minus_6_dimensions(robot_model, stand_positions, num_feet, internal_dims):
    M, h, J_s, qdd = _problem(robot_model, stand_positions, 3, SUPPORT_SETS[num_feet])
    result = SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd)
    assert result.N_P.shape == (12, internal_dims)
    np.testing.assert_allclose(result.P[:, 6:] @ result.N_P, 0.0, atol=1e-9)


@pytest.mark.parametrize("projection", PROJECTIONS)
@pytest.mark.parametrize("num_feet", [2, 3, 4])
def test_torques_and_contact_forces_satisfy_equation_1(robot_model, stand_positions, projection, num_feet):
    for seed in range(3):
        M, h, J_s, qdd = _problem(robot_model, stand_positions, 20 + seed, SUPPORT_SETS[num_feet])
        tau = SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd, projection=projection).tau_m
        F_s = _contact_forces(M=M, h=h, J_s=J_s, qdd=qdd, tau=tau)  # Eq. (23), corrected
        residual = M @ qdd + h + J_s.T @ F_s
        residual[6:] -= tau
        np.testing.assert_allclose(residual, 0.0, atol=1e-8)


def test_weighted_pseudo_inverse_minimizes_the_weighted_torque(robot_model, stand_positions):
    M, h, J_s, qdd = _problem(robot_model, stand_positions, 30, SUPPORT_SETS[4])
    weight = np.tile([4.0, 1.0, 0.25], 4)
    weighted = SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd, torque_weight=weight)
    plain = SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd)
    # Both produce the same motion (the difference lies in the internal-force space) ...
    difference = weighted.tau_m - plain.tau_m
    np.testing.assert_allclose(plain.N_P @ (plain.N_P.T @ difference), difference, atol=1e-8)
    # ... and each is optimal for its own cost: moving along N_P only increases it.
    rng = np.random.default_rng(0)
    for _ in range(20):
        step = plain.N_P @ rng.normal(size=plain.N_P.shape[1]) * 0.1
        t_w = weighted.tau_m + step
        assert t_w @ (weight * t_w) >= weighted.tau_m @ (weight * weighted.tau_m) - 1e-9
        t_p = plain.tau_m + step
        assert t_p @ t_p >= plain.tau_m @ plain.tau_m - 1e-9
    assert not np.allclose(weighted.tau_m, plain.tau_m)


def test_unknown_projection_is_named(robot_model, stand_positions):
    M, h, J_s, qdd = _problem(robot_model, stand_positions, 0, SUPPORT_SETS[4])
    with pytest.raises(ValueError, match=r"projection='lu' is not allowed; allowed: osc, qr, direct"):
        SolveInverseDynamics(M=M, h=h, J_s=J_s, qdd=qdd, projection="lu")
