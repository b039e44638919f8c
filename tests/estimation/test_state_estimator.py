"""The observability-constrained EKF (Bloesch 2012): its math, observability, consistency and robustness."""

import math

import numpy as np
import pytest
from estimator_data import FOOTHOLDS, MakeData, StartFilter
from scipy.stats import chi2

from hosc.estimation.state_estimator import (
    BF_,
    BW_,
    GRAVITY,
    LEG_GATED,
    NUM_ERROR_STATES,
    PHI_,
    R_,
    V_,
    EkfParameters,
    Gamma,
    GroundTruthEstimator,
    LeggedEkf,
    PropagateMean,
    Skew,
    So3Exp,
    So3Log,
    StateEstimator,
    TransitionMatrix,
)
from hosc.model.leg_kinematics import feet_positions_and_jacobians_in_base, leg_inverse_kinematics
from hosc.model.naming import LEGS, NUM_POSITIONS, NUM_VELOCITIES
from hosc.model.terrain import Terrain, TerrainConfig

DT = 0.0025
# Data with the IMU of the filter's model but the simulated robot's kinematic errors (encoder noise and 14-bit
# quantization, about 1.5e-4 rad): the filter's sigma_s = 1 cm and sigma_alpha = 1e-3 rad are a deliberately
# conservative tuning (covering contact-point motion and calibration), not the noise level.
REALISTIC_DATA = EkfParameters(kinematic_noise=1e-4, encoder_noise=1.5e-4)
# The synthetic feet are points (they do not roll), so the filters below run without the rolling correction.
POINT_FEET = EkfParameters(foot_radius=0.0)


def _series_gamma(n, omega, dt, terms=40):
    K = Skew(omega)
    total, power = np.zeros((3, 3)), np.eye(3)
    for i in range(terms):
        total += dt ** (i + n) / math.factorial(i + n) * power
        power = power @ K
    return total


@pytest.mark.parametrize("n", [0, 1, 2, 3])
@pytest.mark.parametrize("rate", [0.0, 1e-7, 0.3, 40.0, 900.0])
def test_gamma_functions_match_their_truncated_series(n, rate):
    omega = rate * np.array([0.48, -0.6, 0.64])
    np.testing.assert_allclose(Gamma(n, omega, DT), _series_gamma(n, omega, DT), rtol=0, atol=1e-12 * DT**n)


def test_gamma_zero_is_the_rotation_and_so3_log_inverts_it():
    rng = np.random.default_rng(0)
    for _ in range(20):
        phi = rng.normal(size=3)
        phi *= rng.uniform(0.0, 3.1) / np.linalg.norm(phi)  # Log returns angles below pi
        R = So3Exp(phi)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        np.testing.assert_allclose(So3Log(R), phi, atol=1e-12)


def _perturb(state, dx):
    r, v, R, b_f, b_w = state
    return (r + dx[R_], v + dx[V_], R @ So3Exp(dx[PHI_]), b_f + dx[BF_], b_w + dx[BW_])


def _difference(a, b):
    """The error state taking b to a (footholds do not move in the prediction)."""
    dx = np.zeros(NUM_ERROR_STATES)
    dx[R_], dx[V_], dx[PHI_] = a[0] - b[0], a[1] - b[1], So3Log(b[2].T @ a[2])
    dx[BF_], dx[BW_] = a[3] - b[3], a[4] - b[4]
    return dx


def _step(state, f_tilde, omega_tilde):
    r, v, R, b_f, b_w = state
    r_next, v_next, R_next = PropagateMean(r, v, R, f_tilde - b_f, omega_tilde - b_w, DT)
    return (r_next, v_next, R_next, b_f, b_w)


def test_transition_jacobian_matches_finite_differences_of_the_discrete_model():
    rng = np.random.default_rng(1)
    state = (
        rng.normal(size=3),
        rng.normal(size=3),
        So3Exp(rng.normal(size=3)),
        0.1 * rng.normal(size=3),
        0.05 * rng.normal(size=3),
    )
    f_tilde, omega_tilde = np.array([1.0, -0.5, 9.9]), np.array([0.8, -1.5, 2.0])
    f_hat, omega = f_tilde - state[3], omega_tilde - state[4]
    Gamma_0 = Gamma(0, omega, DT)
    f_mid = 0.5 * (f_hat + Gamma_0 @ f_hat)
    F = TransitionMatrix(state[2], state[2] @ Gamma_0, DT, f_mid, f_mid, omega, f_hat)
    nominal_next = _step(state, f_tilde, omega_tilde)
    h = 1e-6
    F_numeric = np.zeros((15, 15))
    for j in range(15):
        dx = np.zeros(NUM_ERROR_STATES)
        dx[j] = h
        plus = _difference(_step(_perturb(state, dx), f_tilde, omega_tilde), nominal_next)
        minus = _difference(_step(_perturb(state, -dx), f_tilde, omega_tilde), nominal_next)
        F_numeric[:, j] = (plus - minus)[:15] / (2 * h)
    np.testing.assert_allclose(F[:15, :15], F_numeric, atol=1e-6)
    np.testing.assert_array_equal(F[15:, 15:], np.eye(12))


def test_measurement_jacobian_matches_finite_differences():
    rng = np.random.default_rng(2)
    ekf = LeggedEkf()
    ekf.r, ekf.R = rng.normal(size=3), So3Exp(rng.normal(size=3))
    ekf.feet = rng.normal(size=(4, 3))
    ekf.r_prior, ekf.R_prior, ekf.feet_lin = ekf.r, ekf.R, ekf.feet

    def measurement(dx, i):
        r, R = ekf.r + dx[R_], ekf.R @ So3Exp(dx[PHI_])
        p = ekf.feet[i] + dx[15 + 3 * i : 18 + 3 * i]
        return R.T @ (p - r)

    h = 1e-6
    for i in range(4):
        H_numeric = np.zeros((3, NUM_ERROR_STATES))
        for j in range(NUM_ERROR_STATES):
            dx = np.zeros(NUM_ERROR_STATES)
            dx[j] = h
            H_numeric[:, j] = (measurement(dx, i) - measurement(-dx, i)) / (2 * h)
        np.testing.assert_allclose(ekf.MeasurementJacobian(i), H_numeric, atol=1e-6)


def test_the_attitude_stays_a_rotation_over_many_steps():
    parameters = POINT_FEET
    data = MakeData(5.0, DT, 3, parameters)
    ekf = StartFilter(data[0], parameters)
    estimator = StateEstimator(parameters, period=DT)
    context = estimator.CreateDefaultContext()
    for sample in data[1:]:
        ekf.Predict(sample.f_tilde, sample.omega_tilde, DT)
        ekf.Update(sample.q_joints, np.ones(4))
    np.testing.assert_allclose(ekf.R.T @ ekf.R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(ekf.R), 1.0, atol=1e-12)
    # The system stores the attitude as a unit quaternion.
    q = np.zeros(NUM_POSITIONS)
    q[0], q[6] = 1.0, 0.3
    q[7:] = np.concatenate([leg_inverse_kinematics(leg, FOOTHOLDS[i] - [0, 0, 0.3]) for i, leg in enumerate(LEGS)])
    estimator.SetInitialEstimate(context, q, np.zeros(NUM_VELOCITIES))
    for port, value in (("imu_specific_force", -GRAVITY), ("imu_angular_rate", [0.3, -0.2, 0.5])):
        estimator.GetInputPort(port).FixValue(context, value)
    estimator.GetInputPort("q_joint_measured").FixValue(context, q[7:])
    estimator.GetInputPort("v_joint_measured").FixValue(context, np.zeros(12))
    estimator.GetInputPort("foot_contact").FixValue(context, np.ones(4))
    for _ in range(400):
        context.SetDiscreteState(estimator.EvalUniquePeriodicDiscreteUpdate(context))
    quaternion = estimator.GetOutputPort("state_estimated").Eval(context)[:4]
    assert abs(np.linalg.norm(quaternion) - 1.0) < 1e-12


def test_four_stance_feet_leave_exactly_position_and_yaw_unobservable():
    parameters = POINT_FEET
    data = MakeData(1.0, DT, 4, parameters)
    ekf = StartFilter(data[0], parameters)
    # Stack O = [H_1; H_2 F_1; H_3 F_2 F_1; ...] of the filter's own (observability-constrained) Jacobians.
    blocks, Phi, null = [], np.eye(NUM_ERROR_STATES), None
    for k, sample in enumerate(data[1:]):
        ekf.Predict(sample.f_tilde, sample.omega_tilde, DT)
        if k > 0:
            Phi = ekf.transition @ Phi
        blocks.append(np.vstack([ekf.MeasurementJacobian(i) for i in range(4)]) @ Phi)
        if k == 0:
            null = ekf.UnobservableDirections()
        ekf.Update(sample.q_joints, np.ones(4))
    # Footholds that stand still are never re-linearized, so the Jacobians keep one linearization point each.
    assert ekf.relinearized == 0
    observability = np.vstack(blocks)
    singular_values = np.linalg.svd(observability, compute_uv=False)
    relative = singular_values / singular_values[0]
    assert np.sum(relative > 1e-9) == NUM_ERROR_STATES - 4, relative[-6:]
    np.testing.assert_allclose(observability @ null, 0.0, atol=1e-9 * singular_values[0])


def test_the_filter_is_consistent_over_twenty_seeds():
    # The data follow the filter's model exactly (no extra velocity noise, fixed footholds), so the normalized
    # estimation error squared of the observable block (v, roll and pitch, both biases: 11 dimensions),
    # averaged over the seeds, must lie in its 95 % chi-square band.
    parameters = EkfParameters(velocity_process_noise=0.0, foothold_random_walk=1e-6, foot_radius=0.0)
    seeds, duration, every = 20, 2.0, 20
    nees = np.zeros((seeds, int(round(duration / DT)) // every))
    for seed in range(seeds):
        data = MakeData(duration, DT, seed, parameters)
        ekf = StartFilter(data[0], parameters, initial_error_seed=1000 + seed)
        for k, sample in enumerate(data[1:], start=1):
            ekf.Predict(sample.f_tilde, sample.omega_tilde, DT)
            ekf.Update(sample.q_joints, np.ones(4))
            if k % every == 0:
                tilt = (ekf.R @ So3Log(ekf.R.T @ sample.R))[:2]
                error = np.concatenate([sample.v - ekf.v, tilt, sample.b_f - ekf.b_f, sample.b_w - ekf.b_w])
                T = np.zeros((11, NUM_ERROR_STATES))
                T[0:3, V_], T[3:5, PHI_], T[5:8, BF_], T[8:11, BW_] = np.eye(3), ekf.R[:2], np.eye(3), np.eye(3)
                nees[seed, k // every - 1] = error @ np.linalg.solve(T @ ekf.P @ T.T, error)
    mean = nees.mean(axis=0)
    low, high = chi2.ppf([0.025, 0.975], seeds * 11) / seeds
    assert low <= mean.mean() <= high, (low, mean.mean(), high)
    assert np.mean((mean >= low) & (mean <= high)) >= 0.9, mean


def _slip_run(slip_gate):
    parameters = EkfParameters(slip_gate=slip_gate, foot_radius=0.0)

    def dragged_left_front_foot(t):
        offset = np.zeros((4, 3))
        offset[0, 0] = 0.02 * min(1.0, max(0.0, (t - 1.0) / 0.1))
        return offset

    data = MakeData(2.0, DT, 5, REALISTIC_DATA, moving=False, foot_offset=dragged_left_front_foot)
    ekf = StartFilter(data[0], parameters)
    times, errors, gated = [], [], 0
    for sample in data[1:]:
        ekf.Predict(sample.f_tilde, sample.omega_tilde, DT)
        ekf.Update(sample.q_joints, np.ones(4))
        gated += int(ekf.leg_status[0] == LEG_GATED)
        times.append(sample.t)
        errors.append(np.linalg.norm(ekf.v - sample.v))
    return np.array(times), np.array(errors), gated


def test_a_stance_foot_dragged_two_centimetres_disturbs_the_velocity_briefly():
    # 2 cm in 0.1 s stays inside the gate with StarlETH's sigma_s = 1 cm (d^2 > 17.63 needs about 4 cm of
    # innovation); the three feet that stand still keep the error down, and the foothold random walk absorbs it.
    times, errors, _ = _slip_run(EkfParameters().slip_gate)
    during = (times >= 1.0) & (times <= 1.6)
    assert errors[during].max() < 0.1
    assert np.all(errors[times >= 1.5] < 0.02)


def test_a_foothold_dragged_past_its_noise_is_relinearized_where_its_estimate_is():
    from hosc.estimation.state_estimator import RELINEARIZATION_CHI2

    def dragged(t):  # RF slides 10 cm along y in 2 s, slowly enough for the slip gate to pass it
        offset = np.zeros((4, 3))
        offset[1, 1] = 0.1 * min(1.0, max(0.0, (t - 0.3) / 2.0))
        return offset

    parameters = POINT_FEET
    data = MakeData(3.0, DT, 6, REALISTIC_DATA, moving=False, foot_offset=dragged)
    ekf = StartFilter(data[0], parameters)
    first = ekf.feet_lin.copy()
    limit = math.sqrt(RELINEARIZATION_CHI2) * parameters.kinematic_noise
    assert RELINEARIZATION_CHI2 == pytest.approx(chi2.ppf(0.9995, 3), abs=0.005)
    moves = 0
    for sample in data[1:]:
        ekf.Predict(sample.f_tilde, sample.omega_tilde, DT)
        before = ekf.feet_lin.copy()
        ekf.Update(sample.q_joints, np.ones(4))
        moved = np.flatnonzero(np.any(ekf.feet_lin != before, axis=1))
        for i in moved:
            # Re-linearized where the estimate is now, only once it had moved past the limit.
            np.testing.assert_array_equal(ekf.feet_lin[i], ekf.feet[i])
            assert np.linalg.norm(ekf.feet[i] - before[i]) > limit
        moves += len(moved)
        # The observability constraint holds about the new point: H N = 0.
        H = np.vstack([ekf.MeasurementJacobian(i) for i in range(4)])
        np.testing.assert_allclose(H @ ekf.UnobservableDirections(), 0.0, atol=1e-12)
    assert moves == ekf.relinearized >= 1
    # Only the dragged foot (its estimate followed it) was re-linearized; the others keep their first estimates.
    np.testing.assert_array_equal(ekf.feet_lin[[0, 2, 3]], first[[0, 2, 3]])
    assert ekf.feet[1, 1] - FOOTHOLDS[1, 1] > limit


def test_the_gate_rejects_a_kinematic_outlier_that_would_kick_the_velocity():
    def run(slip_gate):
        ekf = StartFilter(data[0], EkfParameters(slip_gate=slip_gate, foot_radius=0.0))
        peak = 0.0
        for k, sample in enumerate(data[1:]):
            q = sample.q_joints.copy()
            if 200 <= k < 202:
                q[1] += 0.3  # two glitched LF HFE samples: the foot appears 10 cm away
            ekf.Predict(sample.f_tilde, sample.omega_tilde, DT)
            ekf.Update(q, np.ones(4))
            if k == 200:
                assert ekf.leg_status[0] == (LEG_GATED if slip_gate > 0 else 1.0)
            peak = max(peak, np.linalg.norm(ekf.v - sample.v))
        return peak, ekf

    data = MakeData(1.0, DT, 5, REALISTIC_DATA, moving=False)
    peak_gated, ekf = run(EkfParameters().slip_gate)
    peak_ungated, _ = run(0.0)
    assert peak_gated < 0.02
    assert peak_ungated > 5.0 * peak_gated
    # Two gated samples are an outlier, not a slip: the foothold is kept.
    assert np.linalg.norm(ekf.feet[0] - FOOTHOLDS[0]) < 0.005


def test_a_nan_or_out_of_range_imu_sample_is_rejected_and_flagged():
    parameters = POINT_FEET
    data = MakeData(0.5, DT, 6, REALISTIC_DATA)
    ekf = StartFilter(data[0], parameters)
    for k, sample in enumerate(data[1:]):
        f = sample.f_tilde.copy()
        omega = sample.omega_tilde.copy()
        if k == 50:
            f[1] = np.nan
        if k == 60:
            omega[2] = 1e3
        accepted = ekf.Predict(f, omega, DT)
        assert accepted == (k not in (50, 60))
        ekf.Update(sample.q_joints, np.ones(4))
        assert np.all(np.isfinite(ekf.P)) and np.all(np.isfinite(ekf.v))
    assert ekf.rejected_imu == 2
    assert np.linalg.norm(ekf.v - data[-1].v) < 0.02


def test_a_nan_encoder_sample_skips_that_legs_update():
    parameters = POINT_FEET
    data = MakeData(0.2, DT, 7, REALISTIC_DATA)
    ekf = StartFilter(data[0], parameters)
    for k, sample in enumerate(data[1:]):
        q = sample.q_joints.copy()
        if k == 10:
            q[4] = np.nan
        ekf.Predict(sample.f_tilde, sample.omega_tilde, DT)
        ekf.Update(q, np.ones(4))
        if k == 10:
            assert list(ekf.leg_status) == [1.0, 4.0, 1.0, 1.0]
        assert np.all(np.isfinite(ekf.P)) and np.all(np.isfinite(ekf.feet))
    assert ekf.rejected_encoders == 1


@pytest.mark.parametrize(
    "field, value, message",
    [
        (
            "gyro_noise_density",
            -1.0,
            "ekf.gyro_noise_density=-1.0 is out of range; allowed: 0 <= ekf.gyro_noise_density < inf",
        ),
        ("kinematic_noise", 0.0, "ekf.kinematic_noise=0.0 is out of range; allowed: ekf.kinematic_noise > 0"),
        ("slip_gate", math.nan, "ekf.slip_gate=nan is out of range; allowed: 0 <= ekf.slip_gate < inf"),
    ],
)
def test_bad_noise_parameters_name_the_field(field, value, message):
    with pytest.raises(ValueError) as error:
        EkfParameters(**{field: value}).validate()
    assert str(error.value) == message


def test_a_touchdown_initializes_the_foothold_from_the_kinematics():
    parameters = POINT_FEET
    data = MakeData(0.3, DT, 8, REALISTIC_DATA)
    ekf = StartFilter(data[0], parameters)
    contact = np.ones(4)
    for k, sample in enumerate(data[1:]):
        contact[2] = 0.0 if 20 <= k < 60 else 1.0
        ekf.Predict(sample.f_tilde, sample.omega_tilde, DT)
        ekf.Update(sample.q_joints, contact)
        if k == 60:
            assert ekf.leg_status[2] == 2.0
            s, _ = feet_positions_and_jacobians_in_base(sample.q_joints)
            np.testing.assert_allclose(ekf.feet[2], ekf.r + ekf.R @ s[2], atol=1e-12)
            # Its covariance is that of r + R s: at least the base position's, plus the kinematic noise.
            assert np.all(np.diag(ekf.P)[21:24] >= np.diag(ekf.P)[0:3])
    assert np.linalg.norm(ekf.feet[2] - FOOTHOLDS[2]) < 0.02


def test_estimators_share_their_output_ports():
    ekf, truth = StateEstimator(), GroundTruthEstimator()
    names = [ekf.get_output_port(i).get_name() for i in range(ekf.num_output_ports())]
    assert names == ["state_estimated", "covariance", "innovation", "leg_status", "estimator_status"]
    assert names == [truth.get_output_port(i).get_name() for i in range(truth.num_output_ports())]
    for name in names:
        assert ekf.GetOutputPort(name).size() == truth.GetOutputPort(name).size()
    assert ekf.GetOutputPort("state_estimated").size() == NUM_POSITIONS + NUM_VELOCITIES
    assert ekf.GetOutputPort("covariance").size() == NUM_ERROR_STATES**2


@pytest.mark.parametrize("terrain", [None, "stem"])
def test_the_compiled_filter_is_the_reference_filter_step_by_step(terrain):
    from hosc.estimation.state_estimator import (
        LEG_GATED,
        LEG_REJECTED,
        LEG_SWING,
        LEG_TOUCHDOWN,
        LEG_USED,
        CompiledLeggedEkf,
        LeggedEkf,
    )

    parameters = EkfParameters()
    dt = 0.0025

    def slip(t):  # RH slides 3 cm at t = 0.6 s: the gate rejects it, then the foothold is re-initialized; RF is
        # dragged 12 cm along y from 0.1 s to 1.1 s, inside the gate, and re-linearized
        offset = np.zeros((4, 3))
        offset[3, 0] = 0.03 if t > 0.6 else 0.0
        offset[1, 1] = 0.12 * min(1.0, max(0.0, t - 0.1))
        return offset

    data = MakeData(1.2, dt, 11, parameters, foot_offset=slip)
    if terrain == "stem":  # the rolling correction on tilted normals (the feet at y = +-0.185 m of a 0.3 m stem)
        terrain = Terrain(TerrainConfig(kind="stem", stem_radius=0.3))
        assert np.all(np.abs(terrain.normals_at(FOOTHOLDS)[:, 1]) > 0.5)
    filters = [LeggedEkf(parameters, terrain), CompiledLeggedEkf(parameters, terrain)]
    for ekf in filters:
        ekf.Reset(data[0].r, data[0].v, data[0].R, data[0].q_joints, np.ones(4))
    statuses = set()
    for k, sample in enumerate(data[1:], start=1):
        f, omega, q = sample.f_tilde.copy(), sample.omega_tilde.copy(), sample.q_joints.copy()
        contact = np.ones(4)
        if 100 <= k < 160:
            contact[0] = 0.0  # LF in swing, then a touchdown
        if k == 50:
            f[0] = np.nan  # a bad IMU sample
        if k == 70:
            omega[2] = 100.0  # beyond the gyro's range
        if k == 90:
            q[4] = np.nan  # a bad encoder sample of RF
        for ekf in filters:
            ekf.Predict(f, omega, dt)
            ekf.Update(q, contact)
        reference, compiled = filters
        statuses.update(reference.leg_status.tolist())
        # The same arithmetic in another order: agreement to rounding, relative to each quantity's own size
        # (the covariance's entries span 1e-8 to 1).
        for name in ("r", "v", "R", "b_f", "b_w", "feet", "r_prior", "v_prior", "R_prior", "feet_lin"):
            np.testing.assert_allclose(
                getattr(compiled, name), getattr(reference, name), rtol=0, atol=1e-10, err_msg=f"{name}, step {k}"
            )
        scale = np.sqrt(np.outer(np.diag(reference.P), np.diag(reference.P)))
        np.testing.assert_array_less(np.abs(compiled.P - reference.P), 1e-8 * scale + 1e-300, err_msg=f"P, step {k}")
        np.testing.assert_allclose(compiled.innovation, reference.innovation, rtol=0, atol=1e-10)
        np.testing.assert_allclose(compiled.transition, reference.transition, rtol=0, atol=1e-10)
        np.testing.assert_array_equal(compiled.leg_status, reference.leg_status)
        np.testing.assert_array_equal(compiled.contact_count, reference.contact_count)
        np.testing.assert_array_equal(compiled.gated_in_a_row, reference.gated_in_a_row)
        assert (compiled.rejected_imu, compiled.rejected_encoders, compiled.gated, compiled.relinearized) == (
            reference.rejected_imu,
            reference.rejected_encoders,
            reference.gated,
            reference.relinearized,
        )
    # The sequence went through every leg status, so every branch of the update was compared.
    assert statuses == {LEG_SWING, LEG_USED, LEG_TOUCHDOWN, LEG_GATED, LEG_REJECTED}
    assert reference.rejected_imu == 2 and reference.rejected_encoders == 1 and reference.relinearized >= 1
