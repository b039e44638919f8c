"""State estimation: the observability-constrained EKF that fuses the IMU with the legs' kinematics.

The paper's controller runs on "a realistic state estimator" (Hutter 2012, Sec. VIII-A, its reference [3]:
Bloesch et al., RSS 2012). This is that filter. Its nominal state is

    x = (r, v, R, b_f, b_omega, p_1 ... p_4)

with r, v the IMU's position and velocity in the world, R = R_WB its attitude, b_f and b_omega the accelerometer
and gyro biases (IMU frame), and p_i the world positions of the footholds. The error state is

    dx = (dr, dv, dphi, db_f, db_omega, dp_1 ... dp_4) in R^(15 + 3 * 4),   R = R_hat Exp(dphi)

The IMU sits at the base origin with the base's axes (diagrams/station.py mounts it there), so the IMU frame is
the base frame B.

Prediction (one IMU sample, time step dt; f_tilde = R^T (a - g) + b_f + w_f, omega_tilde = omega + b_omega + w_omega):

    omega = omega_tilde - b_omega,   f = f_tilde - b_f
    R+ = R Gamma_0(omega, dt),   a = g + (R + R+) f / 2
    r+ = r + dt v + dt^2 a / 2,   v+ = v + dt a,   biases and footholds unchanged

with Gamma_n(omega, dt) = sum_i dt^(i + n) / (i + n)! [omega x]^i, so Gamma_0 = Exp(omega dt) and
Gamma_1 = dt J_l(omega dt). Measurement, per stance foot i, the foot position in the base frame from the joint
encoders through forward kinematics:

    s_i = R^T (p_i - r) + n_s,   cov = sigma_s^2 I + J_i(alpha) sigma_alpha^2 J_i(alpha)^T

Observability constraint (the "OC" of Bloesch 2012, after Huang et al.): the Jacobians are not evaluated at the
latest estimates but at points that keep the linearized system's unobservable subspace the nonlinear system's
four directions (a common translation of r and all p_i, and yaw about g): the transition F_k uses the prior
estimates at k and k + 1 with

    omega_lin = Log(R_k^T R_k+1) / dt
    f1_lin = 2 / dt^2 R_k^T (r_k+1 - r_k - dt v_k - dt^2 g / 2),   f2_lin = 1 / dt R_k^T (v_k+1 - v_k - dt g)

and the kinematics Jacobian uses each foothold's first estimate. Updates are in Joseph form. A foot that comes
into contact is initialized from the kinematics, p_i = r + R s_i, by state augmentation: its covariance and
cross-covariances are those of that expression (the authors' code instead sets the foothold variance to 1e10 m^2,
which in float64 leaves a Joseph update with about 1e-6 of cancellation error). A per-leg Mahalanobis gate on
the innovation rejects slipping feet (d^2 > 17.63, the 99.95 % point of chi^2(3)); if it would reject every
stance leg, the legs with d^2 <= 1.5 min d^2 are kept.
"""

import dataclasses as dc
import math

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem
from scipy.linalg.lapack import dpotrf as _potrf
from scipy.linalg.lapack import dpotrs as _potrs

from hosc.estimation import ekf_kernels
from hosc.estimation.ekf_kernels import (  # noqa: F401 (the estimator's names too)
    GATED_SAMPLES_BEFORE_REINITIALIZATION,
    GRAVITY,
    LEG_GATED,
    LEG_REJECTED,
    LEG_SWING,
    LEG_TOUCHDOWN,
    LEG_USED,
)
from hosc.linalg import rotation_from_wxyz
from hosc.model.leg_kinematics import feet_positions_and_jacobians_in_base
from hosc.model.naming import NUM_JOINTS, NUM_LEGS, NUM_POSITIONS, NUM_VELOCITIES

# Error-state layout.
R_, V_, PHI_, BF_, BW_ = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
NUM_ERROR_STATES = 15 + 3 * NUM_LEGS


def _foot(i: int) -> slice:
    return slice(15 + 3 * i, 18 + 3 * i)


# Nominal-state layout inside the system's discrete state: r (3), v (3), quaternion of R_WB (4), b_f (3),
# b_omega (3), footholds (12).
NUM_NOMINAL_STATES = 16 + 3 * NUM_LEGS


def Skew(w) -> np.ndarray:
    """[w x], the cross-product matrix."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


# Series coefficients of Gamma_n's K and K^2 terms in powers of t^2, used where the closed forms cancel.
_SERIES_TERMS = 10
_SERIES = {
    n: (
        [(-1) ** j / math.factorial(2 * j + 1 + n) for j in range(_SERIES_TERMS)][::-1],
        [(-1) ** j / math.factorial(2 * j + 2 + n) for j in range(_SERIES_TERMS)][::-1],
    )
    for n in range(4)
}
_SHORT_SERIES = {n: (series_1[-4:], series_2[-4:]) for n, (series_1, series_2) in _SERIES.items()}
_I3 = np.eye(3)
_I3.flags.writeable = False
_E_Z = np.array([0.0, 0.0, 1.0])
# Flat ground's normal under every foot, shared by every update; nothing writes it (left writeable: numba compiles
# read-only arrays as another type, a second specialization of the update).
_FLAT_NORMALS = np.tile(_E_Z, (NUM_LEGS, 1))


def _horner(coefficients, x: float) -> float:
    value = 0.0
    for c in coefficients:
        value = value * x + c
    return value


def _gamma_coefficients(n: int, t: float) -> tuple[float, float]:
    """(c1, c2) with Gamma_n(omega, dt) = dt^n (I / n! + c1 K + c2 K^2), K = [omega dt x], t = |omega dt|.

    From K^3 = -t^2 K: c1 = sum_j (-t^2)^j / (2j + 1 + n)!, c2 = sum_j (-t^2)^j / (2j + 2 + n)!; the series
    where the closed forms would cancel (t < 1; 10 terms keep the relative error under 1e-17, and 4 terms
    already do for t < 0.05, which covers 20 rad/s at 400 Hz), the closed forms above.
    """
    if t < 1.0:
        t2 = t * t
        series_1, series_2 = _SERIES[n] if t >= 0.05 else _SHORT_SERIES[n]
        return _horner(series_1, t2), _horner(series_2, t2)
    s, c = math.sin(t), math.cos(t)
    closed = {
        0: (s / t, (1 - c) / t**2),
        1: ((1 - c) / t**2, (t - s) / t**3),
        2: ((t - s) / t**3, (t**2 / 2 - 1 + c) / t**4),
        3: ((t**2 / 2 - 1 + c) / t**4, (t**3 / 6 - t + s) / t**5),
    }
    return closed[n]


def Gammas(omega, dt: float, orders=(0, 1, 2, 3)) -> list[np.ndarray]:
    """Gamma_n(omega, dt) = sum_{i >= 0} dt^(i + n) / (i + n)! [omega x]^i for the given n (Bloesch 2012)."""
    theta = np.asarray(omega, dtype=float) * dt
    K = Skew(theta)
    K2 = K @ K
    t = math.sqrt(float(theta @ theta))
    result = []
    for n in orders:
        c1, c2 = _gamma_coefficients(n, t)
        result.append(dt**n * (_I3 / math.factorial(n) + c1 * K + c2 * K2))
    return result


def Gamma(n: int, omega, dt: float) -> np.ndarray:
    """Gamma_n(omega, dt) for n = 0 ... 3."""
    if n not in (0, 1, 2, 3):
        raise ValueError(f"n={n!r} is out of range; allowed: 0, 1, 2, 3")
    return Gammas(omega, dt, (n,))[0]


def So3Exp(phi) -> np.ndarray:
    return Gamma(0, phi, 1.0)


def So3Log(R: np.ndarray) -> np.ndarray:
    """The rotation vector of R (|phi| < pi)."""
    cos_angle = min(1.0, max(-1.0, (np.trace(R) - 1.0) / 2.0))
    angle = math.acos(cos_angle)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * w
    if angle > math.pi - 1e-6:
        # Near pi the antisymmetric part vanishes; take the axis from the symmetric part.
        k = int(np.argmax(np.diag(R)))
        axis = (R[:, k] + R[k, :]) / 2.0
        axis[k] = math.sqrt(max(0.0, (R[k, k] + 1.0) / 2.0))
        axis /= np.linalg.norm(axis)
        return angle * axis
    return angle / (2.0 * math.sin(angle)) * w


@dc.dataclass
class EkfParameters:
    """The filter's noise model (StarlETH values of the authors' code, bloesch/LSE ParametersOCEKF.xml)."""

    accelerometer_noise_density: float = 0.002  # sigma_f [m/s^2/sqrt(Hz)]
    gyro_noise_density: float = 0.000873  # sigma_omega [rad/s/sqrt(Hz)]
    accelerometer_bias_random_walk: float = 1e-4  # sigma_bf [m/s^3/sqrt(Hz)]
    gyro_bias_random_walk: float = 6.18e-4  # sigma_bomega [rad/s^2/sqrt(Hz)]
    # Extra white acceleration noise on v, for unmodelled effects (impacts, contact compliance) [m/s^2/sqrt(Hz)].
    # The authors' filter used 1.28 on the real StarlETH; on the simulated robot, whose IMU model is exact, that
    # much lets every contact change kick the velocity estimate by 3-4 cm/s (enough, through the base's
    # velocity gain, to unload a lightly loaded stance foot), and 0.2 walks where 1.28 fell (FlatWalk, seeds
    # 1001 and 1002).
    velocity_process_noise: float = 0.2
    foothold_random_walk: float = 0.001  # sigma_p, slip expected of a stance foot [m/s/sqrt(Hz)]
    kinematic_noise: float = 0.01  # sigma_s, leg kinematics and contact point [m]
    # Radius of the spherical feet [m] (0: point feet). A sphere rolls: see the rolling correction below.
    foot_radius: float = 0.015
    encoder_noise: float = 0.001  # sigma_alpha [rad]
    initial_position_std: float = 0.01  # [m]
    initial_velocity_std: float = 0.1  # [m/s]
    initial_attitude_std: float = 0.01  # [rad]
    initial_accelerometer_bias_std: float = 0.02  # [m/s^2]
    initial_gyro_bias_std: float = 0.0175  # [rad/s]
    # Mahalanobis gate on each stance leg's innovation (0 disables it) [-]; 17.63 ~ chi^2(3) at 99.95 %.
    slip_gate: float = 17.63
    # Samples beyond these are rejected as sensor faults: specific force [m/s^2], angular rate [rad/s],
    # and joint angles beyond |q| [rad].
    max_specific_force: float = 160.0
    max_angular_rate: float = 35.0
    max_joint_angle: float = 2 * math.pi

    def validate(self, prefix: str = "ekf") -> None:
        for field in dc.fields(self):
            value = getattr(self, field.name)
            if not (value >= 0.0 and math.isfinite(value)):
                raise ValueError(
                    f"{prefix}.{field.name}={value!r} is out of range; allowed: 0 <= {prefix}.{field.name} < inf"
                )
        for name in ("kinematic_noise", "max_specific_force", "max_angular_rate", "max_joint_angle"):
            if getattr(self, name) <= 0.0:
                raise ValueError(
                    f"{prefix}.{name}={getattr(self, name)!r} is out of range; allowed: {prefix}.{name} > 0"
                )


def TransitionMatrix(R_k, R_next, dt, f_r, f_v, omega, f_hat, out=None, gammas=None) -> np.ndarray:
    """The error-state transition F of one prediction step.

    With the measured omega and f and f_r = f_v = (f + Gamma_0 f) / 2, R_next = R_k Gamma_0, this is the exact
    Jacobian of the discrete model above; the observability-constrained filter passes (f1_lin, f2_lin,
    omega_lin) and the priors instead. The bias columns always use f_hat, the bias-corrected measurement.
    """
    F = np.eye(NUM_ERROR_STATES) if out is None else out
    Gamma_0, Gamma_1 = Gammas(omega, dt, (0, 1)) if gammas is None else gammas
    F[V_, PHI_] = -dt * R_k @ Skew(f_v)
    F[V_, BF_] = -0.5 * dt * (R_k + R_next)
    F[V_, BW_] = 0.5 * dt * R_next @ Skew(f_hat) @ Gamma_1.T
    F[R_, V_] = dt * _I3
    F[R_, PHI_] = -0.5 * dt * dt * R_k @ Skew(f_r)
    F[R_, BF_] = 0.5 * dt * F[V_, BF_]
    F[R_, BW_] = 0.5 * dt * F[V_, BW_]
    F[PHI_, PHI_] = Gamma_0.T
    F[PHI_, BW_] = -Gamma_1.T
    return F


def PropagateMean(r, v, R, f_hat, omega, dt: float, Gamma_0=None):
    """The discrete model's mean step: (r+, v+, R+) from bias-corrected specific force and angular rate."""
    R_next = R @ (Gammas(omega, dt, (0,))[0] if Gamma_0 is None else Gamma_0)
    a = GRAVITY + 0.5 * (R + R_next) @ f_hat
    return r + dt * v + 0.5 * dt * dt * a, v + dt * a, R_next


# A foothold is re-linearized when its estimate has moved from its linearization point by more than
# sqrt(RELINEARIZATION_CHI2) kinematic noise figures (sigma_s): chi^2(3) at 99.95 %. Its first estimate is one
# kinematic measurement, off by about sigma_s in each axis, so the estimate settling from it moves it by less than
# that but for 1 in 2000 touchdowns; a move beyond it is the foot's or the estimate's drift.
RELINEARIZATION_CHI2 = 17.73


class LeggedEkf:
    """The filter's algorithm on numpy arrays (the LeafSystem below keeps its state in the Drake context).

    Attributes are the nominal state (r, v, R, b_f, b_omega, feet (4, 3)), the covariance P (27 x 27), the
    observability-constrained linearization memory (the previous prior r, v, R and each foothold's first
    estimate) and per-leg contact counters.
    """

    def __init__(self, parameters: EkfParameters | None = None, terrain=None):
        """terrain: the surface the feet stand on (its normals_at(points) gives the outward normal at the surface
        point closest to each foot), for the rolling correction; None for flat ground (normal e_z)."""
        self.parameters = parameters or EkfParameters()
        self.parameters.validate()
        self.terrain = terrain
        p = self.parameters
        self.Q_f = p.accelerometer_noise_density**2
        self.Q_w = p.gyro_noise_density**2
        self.Q_bf = p.accelerometer_bias_random_walk**2
        self.Q_bw = p.gyro_bias_random_walk**2
        self.Q_v = p.velocity_process_noise**2
        self.Q_p = p.foothold_random_walk**2
        self.R_s = p.kinematic_noise**2
        # A foothold's estimate that has drifted from its linearization point (RELINEARIZATION_CHI2) is
        # re-linearized where it now is, as at a touchdown: Jacobians taken about a foothold centimetres away from
        # its estimate make the corrections inconsistent (on a long four-foot stand after a trot, the heading and
        # the lateral position stopped following the robot while the footholds drifted).
        self.relinearization_distance = math.sqrt(RELINEARIZATION_CHI2) * p.kinematic_noise
        self.R_alpha = p.encoder_noise**2
        self.r = np.zeros(3)
        self.v = np.zeros(3)
        self.R = np.eye(3)
        self.b_f = np.zeros(3)
        self.b_w = np.zeros(3)
        self.feet = np.zeros((NUM_LEGS, 3))
        self.P = np.eye(NUM_ERROR_STATES)
        self.r_prior = np.zeros(3)
        self.v_prior = np.zeros(3)
        self.R_prior = np.eye(3)
        self.feet_lin = np.zeros((NUM_LEGS, 3))
        self.contact_count = np.zeros(NUM_LEGS, dtype=int)
        self.foot_attitude_at_touchdown = np.tile(np.eye(3), (NUM_LEGS, 1, 1))
        self.gated_in_a_row = np.zeros(NUM_LEGS, dtype=int)
        self.last_imu = np.array([0.0, 0.0, 9.81, 0.0, 0.0, 0.0])
        self.innovation = np.zeros((NUM_LEGS, 3))
        self.leg_status = np.zeros(NUM_LEGS)
        self.rejected_imu = 0
        self.rejected_encoders = 0
        self.gated = 0
        self.relinearized = 0
        self._noise_dt = None
        self.transition = np.eye(NUM_ERROR_STATES)  # F of the latest prediction
        self._identity = np.eye(NUM_ERROR_STATES)

    # -- initialization ----------------------------------------------------------------------------------
    def Reset(self, r, v, R, q_joints, contact, *, b_f=None, b_w=None) -> None:
        """Starts from a pose (the robot's known initial pose), with the initial covariance of the parameters."""
        p = self.parameters
        self.r, self.v, self.R = np.array(r, float), np.array(v, float), np.array(R, float)
        self.b_f = np.zeros(3) if b_f is None else np.array(b_f, float)
        self.b_w = np.zeros(3) if b_w is None else np.array(b_w, float)
        std = np.concatenate(
            [
                np.full(3, p.initial_position_std),
                np.full(3, p.initial_velocity_std),
                np.full(3, p.initial_attitude_std),
                np.full(3, p.initial_accelerometer_bias_std),
                np.full(3, p.initial_gyro_bias_std),
                np.ones(3 * NUM_LEGS),
            ]
        )
        self.P = np.diag(std**2)
        self.r_prior, self.v_prior, self.R_prior = self.r.copy(), self.v.copy(), self.R.copy()
        self.contact_count[:] = 0
        s, J = feet_positions_and_jacobians_in_base(q_joints)
        q_legs = np.asarray(q_joints, dtype=float).reshape(NUM_LEGS, 3)
        for i in range(NUM_LEGS):
            self._InitializeFoot(i, s[i], J[i], q_legs[i])
            self.contact_count[i] = 1 if contact[i] > 0.5 else 0

    def FootNormals(self) -> np.ndarray:
        """The terrain's outward normal under each foothold estimate (4, 3)."""
        if self.terrain is None:
            return _FLAT_NORMALS
        return np.ascontiguousarray(self.terrain.normals_at(self.feet), dtype=float)

    def _RollingDisplacement(self, i: int, q_leg: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """rho phi_i x n: how far foot i's centre has rolled since touchdown (world frame).

        A sphere rolling without slipping on a surface of normal n moves its centre by rho omega x n; phi_i is the
        foot's rotation since touchdown (about a nearly constant axis during a stance).
        """
        if self.parameters.foot_radius == 0.0:
            return np.zeros(3)
        phi = So3Log(self.R @ _ShankAttitude(q_leg) @ self.foot_attitude_at_touchdown[i].T)
        return self.parameters.foot_radius * np.cross(phi, normal)

    def _InitializeFoot(self, i: int, s_i: np.ndarray, J_i: np.ndarray, q_leg: np.ndarray) -> None:
        """p_i = r + R s_i with the covariance of that expression (state augmentation)."""
        self.foot_attitude_at_touchdown[i] = self.R @ _ShankAttitude(q_leg)
        self.feet[i] = self.r + self.R @ s_i
        self.feet_lin[i] = self.feet[i]
        A = np.zeros((3, NUM_ERROR_STATES))
        A[:, R_] = np.eye(3)
        A[:, PHI_] = -self.R @ Skew(s_i)
        row = A @ self.P
        foot = _foot(i)
        block = row @ A.T + self.R @ self._KinematicsCovariance(J_i) @ self.R.T
        self.P[foot, :] = row
        self.P[:, foot] = row.T
        self.P[foot, foot] = block

    def _KinematicsCovariance(self, J_i: np.ndarray) -> np.ndarray:
        return self.R_s * np.eye(3) + self.R_alpha * (J_i @ J_i.T)

    # -- prediction ------------------------------------------------------------------------------------------
    def _ProcessNoise(self, dt: float, Gamma_2: np.ndarray, Gamma_3: np.ndarray) -> np.ndarray:
        """W of the prediction step (Bloesch 2012; the blocks of the authors' code)."""
        if self._noise_dt != dt:
            W = np.zeros((NUM_ERROR_STATES, NUM_ERROR_STATES))
            Q_f, Q_bf = self.Q_f, self.Q_bf
            W[R_, R_] = (dt**3 / 3 * Q_f + dt**5 / 20 * Q_bf) * _I3
            W[R_, V_] = (dt**2 / 2 * Q_f + dt**4 / 8 * Q_bf) * _I3
            W[V_, R_] = W[R_, V_]
            W[V_, V_] = (dt * Q_f + dt**3 / 3 * Q_bf + dt * self.Q_v) * _I3
            W[BF_, BF_] = dt * Q_bf * _I3
            W[BW_, BW_] = dt * self.Q_bw * _I3
            for i in range(NUM_LEGS):
                W[_foot(i), _foot(i)] = dt * self.Q_p * _I3
            self._noise_constant, self._noise_dt = W, dt
        W = self._noise_constant.copy()
        W[R_, BF_] = -(dt**3) / 6 * self.Q_bf * self.R
        W[BF_, R_] = W[R_, BF_].T
        W[V_, BF_] = -(dt**2) / 2 * self.Q_bf * self.R
        W[BF_, V_] = W[V_, BF_].T
        W[PHI_, PHI_] = dt * self.Q_w * _I3 + (Gamma_3 + Gamma_3.T) * self.Q_bw
        W[PHI_, BW_] = -Gamma_2.T * self.Q_bw
        W[BW_, PHI_] = W[PHI_, BW_].T
        return W

    def CheckImu(self, f_tilde, omega_tilde) -> bool:
        """Whether a sample is finite and within the sensor's range (a NaN fails both comparisons)."""
        p = self.parameters
        return bool(
            float(f_tilde @ f_tilde) <= p.max_specific_force**2
            and float(omega_tilde @ omega_tilde) <= p.max_angular_rate**2
        )

    def Predict(self, f_tilde, omega_tilde, dt: float) -> bool:
        """One IMU step; a rejected sample is replaced by the last good one. Returns whether it was accepted."""
        accepted = self.CheckImu(f_tilde, omega_tilde)
        if accepted:
            self.last_imu = np.concatenate([f_tilde, omega_tilde])
        else:
            self.rejected_imu += 1
        f_hat = self.last_imu[:3] - self.b_f
        omega = self.last_imu[3:] - self.b_w
        R_k = self.R
        Gamma_0, _, Gamma_2, Gamma_3 = Gammas(omega, dt)
        r_next, v_next, R_next = PropagateMean(self.r, self.v, R_k, f_hat, omega, dt, Gamma_0)

        # Observability-constrained linearization points from the priors at k and k + 1.
        R_lin, r_lin, v_lin = self.R_prior, self.r_prior, self.v_prior
        omega_lin = So3Log(R_lin.T @ R_next) / dt
        f1_lin = 2.0 / dt**2 * R_lin.T @ (r_next - r_lin - dt * v_lin - 0.5 * dt**2 * GRAVITY)
        f2_lin = 1.0 / dt * R_lin.T @ (v_next - v_lin - dt * GRAVITY)
        F = TransitionMatrix(
            R_lin,
            R_next,
            dt,
            f1_lin,
            f2_lin,
            omega_lin,
            f_hat,
            out=self._identity.copy(),
            gammas=Gammas(omega_lin, dt, (0, 1)),
        )
        self.P = F @ self.P @ F.T + self._ProcessNoise(dt, Gamma_2, Gamma_3)
        self.transition = F
        self.r, self.v, self.R = r_next, v_next, R_next
        self.r_prior, self.v_prior, self.R_prior = r_next.copy(), v_next.copy(), R_next.copy()
        return accepted

    # -- kinematic update ----------------------------------------------------------------------------------
    def MeasurementJacobian(self, i: int, out=None) -> np.ndarray:
        """H_i of foot i's measurement at the observability-constrained point (prior R, r; first p_i)."""
        C = self.R_prior.T
        H = np.zeros((3, NUM_ERROR_STATES)) if out is None else out
        H[:, R_] = -C
        H[:, PHI_] = Skew(C @ (self.feet_lin[i] - self.r_prior))
        H[:, _foot(i)] = C
        return H

    def Update(self, q_joints, contact) -> None:
        """Contact bookkeeping, foothold initialization at touchdown and the stance legs' kinematic update."""
        self.leg_status[:] = LEG_SWING
        self.innovation[:] = 0.0
        q_legs = np.asarray(q_joints, dtype=float).reshape(NUM_LEGS, 3)
        legs_valid = np.all(np.isfinite(q_legs) & (np.abs(q_legs) <= self.parameters.max_joint_angle), axis=1)
        if not np.all(legs_valid):
            self.rejected_encoders += 1
        s, J = feet_positions_and_jacobians_in_base(np.where(legs_valid[:, None], q_legs, 0.0))
        stance = []
        for i in range(NUM_LEGS):
            if contact[i] <= 0.5:
                self.contact_count[i] = 0
                continue
            if not legs_valid[i]:
                self.leg_status[i] = LEG_REJECTED
                continue
            if self.contact_count[i] == 0:
                self._InitializeFoot(i, s[i], J[i], q_legs[i])
                self.contact_count[i] = 1
                self.leg_status[i] = LEG_TOUCHDOWN
                continue
            self.contact_count[i] += 1
            stance.append(i)
        if not stance:
            return
        m = len(stance)
        C = self.R.T
        normals = self.FootNormals()
        H = np.zeros((3 * m, NUM_ERROR_STATES))
        Rm = np.zeros((3 * m, 3 * m))
        y = np.empty(3 * m)
        for k, i in enumerate(stance):
            rows = slice(3 * k, 3 * k + 3)
            self.MeasurementJacobian(i, H[rows])
            Rm[rows, rows] = self._KinematicsCovariance(J[i])
            y[rows] = s[i] - C @ (self.feet[i] + self._RollingDisplacement(i, q_legs[i], normals[i]) - self.r)
        PHt = self.P @ H.T
        S = H @ PHt + Rm
        if self.parameters.slip_gate > 0.0:
            blocks = np.array([S[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] for k in range(m)])
            y_legs = y.reshape(m, 3)
            d2 = np.einsum("ki,ki->k", y_legs, np.linalg.solve(blocks, y_legs[:, :, None])[:, :, 0])
            keep = d2 <= self.parameters.slip_gate
            if not np.any(keep):
                keep = d2 <= 1.5 * d2.min()
            if not np.all(keep):
                for k in np.flatnonzero(~keep):
                    self.leg_status[stance[k]] = LEG_GATED
                    self.innovation[stance[k]] = y_legs[k]
                    self.gated += 1
                    self.gated_in_a_row[stance[k]] += 1
                    if self.gated_in_a_row[stance[k]] >= GATED_SAMPLES_BEFORE_REINITIALIZATION:
                        # The foot has moved: the next sample re-initializes its foothold where it now is.
                        self.contact_count[stance[k]] = 0
                        self.gated_in_a_row[stance[k]] = 0
                rows = np.repeat(3 * np.flatnonzero(keep), 3) + np.tile(np.arange(3), int(keep.sum()))
                stance = [leg for k, leg in enumerate(stance) if keep[k]]
                H, y, Rm, PHt = H[rows], y[rows], Rm[np.ix_(rows, rows)], PHt[:, rows]
                S = S[np.ix_(rows, rows)]
        # K = P H^T S^-1 through LAPACK's Cholesky directly (scipy's cho_factor / cho_solve wrappers cost
        # about 30 us per call here, more than the factorization).
        factor, info = _potrf(S, lower=True)
        if info != 0:
            raise np.linalg.LinAlgError(f"innovation covariance is not positive definite (potrf info {info})")
        K = _potrs(factor, PHt.T, lower=True)[0].T
        dx = K @ y
        IKH = self._identity - K @ H
        P = IKH @ self.P @ IKH.T + K @ Rm @ K.T
        self.P = 0.5 * (P + P.T)
        self.r = self.r + dx[R_]
        self.v = self.v + dx[V_]
        # Exp keeps R orthonormal to rounding, and the quaternion round trip of the system's state
        # re-normalizes it every step.
        self.R = self.R @ So3Exp(dx[PHI_])
        self.b_f = self.b_f + dx[BF_]
        self.b_w = self.b_w + dx[BW_]
        self.feet = self.feet + dx[15:].reshape(NUM_LEGS, 3)
        for k, i in enumerate(stance):
            self.gated_in_a_row[i] = 0
            self.leg_status[i] = LEG_USED
            self.innovation[i] = y[3 * k : 3 * k + 3]
            if np.sum((self.feet[i] - self.feet_lin[i]) ** 2) > self.relinearization_distance**2:
                self.feet_lin[i] = self.feet[i]
                self.relinearized += 1

    def UnobservableDirections(self) -> np.ndarray:
        """The four unobservable error-state directions (columns) at the current linearization point.

        A common translation of the base and all footholds (x, y, z), and a rotation of everything about the
        world's vertical (yaw). The observability-constrained Jacobians keep H N = 0 and F_k N_k = N_k+1.
        """
        null = np.zeros((NUM_ERROR_STATES, 4))
        for i in range(3):
            null[i, i] = 1.0
            null[15 + i :: 3, i] = 1.0
        up = np.array([0.0, 0.0, 1.0])
        null[R_, 3] = -Skew(self.r_prior) @ up
        null[V_, 3] = -Skew(self.v_prior) @ up
        null[PHI_, 3] = self.R_prior.T @ up
        for foot in range(NUM_LEGS):
            null[_foot(foot), 3] = -Skew(self.feet_lin[foot]) @ up
        return null

    # -- (de)serialization for the LeafSystem's discrete state ------------------------------------------------
    def NominalVector(self) -> np.ndarray:
        quaternion = RotationMatrix(self.R).ToQuaternion().wxyz()
        return np.concatenate([self.r, self.v, quaternion, self.b_f, self.b_w, self.feet.ravel()])

    def MemoryVector(self) -> np.ndarray:
        quaternion = RotationMatrix(self.R_prior).ToQuaternion().wxyz()
        counters = [self.rejected_imu, self.rejected_encoders, self.gated]
        return np.concatenate(
            [
                self.r_prior,
                self.v_prior,
                quaternion,
                self.feet_lin.ravel(),
                self.contact_count,
                self.last_imu,
                counters,
                self.foot_attitude_at_touchdown.ravel(),
                self.gated_in_a_row,
                [self.relinearized],
            ]
        )

    def Load(self, nominal, covariance, memory) -> None:
        self.r, self.v = nominal[0:3].copy(), nominal[3:6].copy()
        self.R = rotation_from_wxyz(nominal[6:10])
        self.b_f, self.b_w = nominal[10:13].copy(), nominal[13:16].copy()
        self.feet = nominal[16:].reshape(NUM_LEGS, 3).copy()
        self.P = np.array(covariance).reshape(NUM_ERROR_STATES, NUM_ERROR_STATES)
        self.r_prior, self.v_prior = memory[0:3].copy(), memory[3:6].copy()
        self.R_prior = rotation_from_wxyz(memory[6:10])
        self.feet_lin = memory[10:22].reshape(NUM_LEGS, 3).copy()
        self.contact_count = memory[22:26].astype(int)
        self.last_imu = memory[26:32].copy()
        self.rejected_imu, self.rejected_encoders, self.gated = (int(x) for x in memory[32:35])
        self.foot_attitude_at_touchdown = memory[35:71].reshape(NUM_LEGS, 3, 3).copy()
        self.gated_in_a_row = memory[71:75].astype(int)
        self.relinearized = int(memory[75])


MEMORY_SIZE = 76

_SERIES_1 = np.array([_SERIES[n][0] for n in range(4)])
_SERIES_2 = np.array([_SERIES[n][1] for n in range(4)])
_EKF_STATE_SIZE = 42


class CompiledLeggedEkf(LeggedEkf):
    """LeggedEkf with Predict and Update compiled (hosc.estimation.ekf_kernels): the same filter and results;
    LeggedEkf's own methods are the specification it is tested against."""

    def __init__(self, parameters: EkfParameters | None = None, terrain=None):
        super().__init__(parameters, terrain)
        p = self.parameters
        # The kernels' constant arguments, built once rather than at every update.
        self._noise_variances = np.array([self.Q_bf, self.Q_w, self.Q_bw])
        self._imu_limits = np.array([p.max_specific_force, p.max_angular_rate])
        self._update_parameters = np.array(
            [self.R_s, self.R_alpha, p.foot_radius, p.slip_gate, p.max_joint_angle, self.relinearization_distance**2]
        )

    def _Pack(self) -> np.ndarray:
        state = np.empty(_EKF_STATE_SIZE)
        state[0:3], state[3:6], state[6:15] = self.r, self.v, self.R.ravel()
        state[15:18], state[18:21] = self.b_f, self.b_w
        state[21:24], state[24:27], state[27:36] = self.r_prior, self.v_prior, self.R_prior.ravel()
        state[36:42] = self.last_imu
        return state

    def _Unpack(self, state: np.ndarray) -> None:
        self.r, self.v, self.R = state[0:3].copy(), state[3:6].copy(), state[6:15].reshape(3, 3).copy()
        self.b_f, self.b_w = state[15:18].copy(), state[18:21].copy()
        self.r_prior, self.v_prior = state[21:24].copy(), state[24:27].copy()
        self.R_prior = state[27:36].reshape(3, 3).copy()
        self.last_imu = state[36:42].copy()

    def Predict(self, f_tilde, omega_tilde, dt: float) -> bool:
        if self._noise_dt != dt:
            self._ProcessNoise(dt, np.zeros((3, 3)), np.zeros((3, 3)))  # its dt-dependent constant part
        state = self._Pack()
        self.P = np.ascontiguousarray(self.P, dtype=float)
        accepted, self.transition = ekf_kernels.predict(
            np.asarray(f_tilde, dtype=float),
            np.asarray(omega_tilde, dtype=float),
            float(dt),
            state,
            self.P,
            self._noise_constant,
            self._noise_variances,
            self._imu_limits,
            _SERIES_1,
            _SERIES_2,
        )
        if not accepted:
            self.rejected_imu += 1
        self._Unpack(state)
        return bool(accepted)

    def Update(self, q_joints, contact) -> None:
        state = self._Pack()
        self.P = np.ascontiguousarray(self.P, dtype=float)
        self.feet = np.ascontiguousarray(self.feet, dtype=float)
        self.feet_lin = np.ascontiguousarray(self.feet_lin, dtype=float)
        self.contact_count = np.asarray(self.contact_count, dtype=np.int64)
        self.gated_in_a_row = np.asarray(self.gated_in_a_row, dtype=np.int64)
        self.leg_status = np.asarray(self.leg_status, dtype=float)
        counters = np.array([self.rejected_imu, self.rejected_encoders, self.gated, self.relinearized], dtype=np.int64)
        memory = ekf_kernels.EkfMemory(
            state=state,
            P=self.P,
            feet=self.feet,
            feet_lin=self.feet_lin,
            attitude_at_touchdown=self.foot_attitude_at_touchdown,
            contact_count=self.contact_count,
            gated_in_a_row=self.gated_in_a_row,
            counters=counters,
        )
        ok = ekf_kernels.update(
            np.asarray(q_joints, dtype=float),
            np.asarray(contact, dtype=float),
            self.FootNormals(),
            memory,
            self.leg_status,
            self.innovation,
            self._update_parameters,
            _SERIES_1,
            _SERIES_2,
        )
        self.rejected_imu, self.rejected_encoders, self.gated, self.relinearized = (int(x) for x in counters)
        self._Unpack(state)
        if not ok:
            raise np.linalg.LinAlgError("innovation covariance is not positive definite")


def _ShankAttitude(q_leg) -> np.ndarray:
    """The shank's (and foot's) attitude in the base frame: R_x(HAA) R_y(HFE + KFE) (hosc/model/leg_kinematics.py)."""
    haa, pitch = q_leg[0], q_leg[1] + q_leg[2]
    ca, sa, cp, sp = math.cos(haa), math.sin(haa), math.cos(pitch), math.sin(pitch)
    R_x = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    R_y = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return R_x @ R_y


# imu samples rejected, encoder samples rejected, stance updates gated, 1 if this sample was bad, footholds
# re-linearized
STATUS_SIZE = 5


class StateEstimator(LeafSystem):
    """The OC-EKF (Bloesch 2012) at the controller rate, with its estimate in the controller's state layout.

    .. pydrake_system::

        name: StateEstimator
        input_ports:
        - imu_specific_force
        - imu_angular_rate
        - q_joint_measured
        - v_joint_measured
        - foot_contact
        output_ports:
        - state_estimated
        - covariance
        - innovation
        - leg_status
        - estimator_status

    `state_estimated` is [q (19); v (18)] as the plant orders it: base quaternion and position from the filter,
    base angular velocity R (omega_tilde - b_omega) and linear velocity in the world frame, joints as measured.
    `covariance` is the 27 x 27 error-state covariance (row-major), `innovation` each leg's kinematic
    innovation (zero for legs not used), `leg_status` per leg: 0 swing, 1 used, 2 touchdown (foothold
    initialized), 3 gated as slipping, 4 encoder sample rejected; `estimator_status` the counts of rejected IMU
    samples, rejected encoder samples and gated stance updates, 1.0 when the latest sample was rejected, and the
    count of footholds re-linearized (LeggedEkf.Update). `RunStatistics(context)` reads the counts for the metrics.

    The update runs at `offset` within each period, so that the estimate is ready before the controller's tick
    (the estimator runs first in the robot's 400 Hz loop).
    """

    def __init__(
        self,
        parameters: EkfParameters | None = None,
        *,
        period: float = 0.0025,
        offset: float = 0.0,
        initial_q: np.ndarray | None = None,
        initial_v: np.ndarray | None = None,
        terrain=None,
    ):
        """initial_q, initial_v: the pose the filter starts at by default (as SetInitialEstimate, all four feet in
        contact); without them the default state is all zeros and SetInitialEstimate must set it. terrain: the
        controller's terrain model (hosc.model.terrain.Terrain), whose normals the rolling feet roll on; None for
        flat ground."""
        super().__init__()
        if not period > 0:
            raise ValueError(f"period={period!r} is out of range; allowed: period > 0")
        if not 0.0 <= offset < period:
            raise ValueError(f"offset={offset!r} is out of range; allowed: 0 <= offset < period={period!r}")
        self.parameters = parameters or EkfParameters()
        self.parameters.validate()
        self.period = period
        self.terrain = terrain
        self._ekf = CompiledLeggedEkf(self.parameters, terrain)
        self._f = self.DeclareVectorInputPort("imu_specific_force", 3)
        self._omega = self.DeclareVectorInputPort("imu_angular_rate", 3)
        self._q_joints = self.DeclareVectorInputPort("q_joint_measured", NUM_JOINTS)
        self._v_joints = self.DeclareVectorInputPort("v_joint_measured", NUM_JOINTS)
        self._contact = self.DeclareVectorInputPort("foot_contact", NUM_LEGS)
        estimate = np.zeros(NUM_POSITIONS + NUM_VELOCITIES)
        estimate[0] = 1.0
        default = {
            "nominal": np.zeros(NUM_NOMINAL_STATES),
            "covariance": np.zeros(NUM_ERROR_STATES**2),
            "memory": np.zeros(MEMORY_SIZE),
            "estimate": estimate,
            "innovation": np.zeros(3 * NUM_LEGS),
            "leg_status": np.zeros(NUM_LEGS),
            "status": np.zeros(STATUS_SIZE),
        }
        if initial_q is not None:
            default = self._InitialVectors(initial_q, np.zeros(NUM_VELOCITIES) if initial_v is None else initial_v)
        self._nominal = self.DeclareDiscreteState(default["nominal"])
        self._covariance = self.DeclareDiscreteState(default["covariance"])
        self._memory = self.DeclareDiscreteState(default["memory"])
        self._estimate = self.DeclareDiscreteState(BasicVector(default["estimate"]))
        self._innovation = self.DeclareDiscreteState(default["innovation"])
        self._leg_status = self.DeclareDiscreteState(default["leg_status"])
        self._status = self.DeclareDiscreteState(default["status"])
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._Update)
        self.DeclareStateOutputPort("state_estimated", self._estimate)
        self.DeclareStateOutputPort("covariance", self._covariance)
        self.DeclareStateOutputPort("innovation", self._innovation)
        self.DeclareStateOutputPort("leg_status", self._leg_status)
        self.DeclareStateOutputPort("estimator_status", self._status)

    def SetInitialEstimate(self, context, q: np.ndarray, v: np.ndarray, contact=(1, 1, 1, 1), *, b_f=None, b_w=None):
        """Starts the filter at a known pose (q, v in the plant's layout) with the given feet in contact."""
        vectors = self._InitialVectors(q, v, contact, b_f=b_f, b_w=b_w)
        for index, name in self._StateNames():
            context.get_mutable_discrete_state(index).SetFromVector(vectors[name])

    def _InitialVectors(self, q, v, contact=(1, 1, 1, 1), *, b_f=None, b_w=None) -> dict[str, np.ndarray]:
        ekf = self._ekf
        R = rotation_from_wxyz(q[0:4])
        ekf.Reset(q[4:7], v[3:6], R, q[7:], contact, b_f=b_f, b_w=b_w)
        return self._Vectors(q[7:], v[6:], R.T @ v[0:3] + ekf.b_w, accepted=True)

    def _StateNames(self):
        return (
            (self._nominal, "nominal"),
            (self._covariance, "covariance"),
            (self._memory, "memory"),
            (self._estimate, "estimate"),
            (self._innovation, "innovation"),
            (self._leg_status, "leg_status"),
            (self._status, "status"),
        )

    def Filter(self, context) -> LeggedEkf:
        """The filter as it stands in this context (a copy: changing it does not change the context)."""
        ekf = LeggedEkf(self.parameters, self.terrain)
        ekf.Load(
            context.get_discrete_state(self._nominal).value(),
            context.get_discrete_state(self._covariance).value(),
            context.get_discrete_state(self._memory).value(),
        )
        return ekf

    def _Store(self, discrete_state, q_joints, v_joints, omega_tilde, *, accepted: bool) -> None:
        vectors = self._Vectors(q_joints, v_joints, omega_tilde, accepted=accepted)
        for index, name in self._StateNames():
            discrete_state.set_value(index, vectors[name])

    def _Vectors(self, q_joints, v_joints, omega_tilde, *, accepted: bool) -> dict[str, np.ndarray]:
        """The system's state vectors for the filter as it stands (self._ekf) and these joint readings."""
        ekf = self._ekf
        nominal = ekf.NominalVector()
        estimate = np.empty(NUM_POSITIONS + NUM_VELOCITIES)
        estimate[0:4] = nominal[6:10]
        estimate[4:7] = ekf.r
        estimate[7:NUM_POSITIONS] = q_joints
        estimate[NUM_POSITIONS : NUM_POSITIONS + 3] = ekf.R @ (omega_tilde - ekf.b_w)
        estimate[NUM_POSITIONS + 3 : NUM_POSITIONS + 6] = ekf.v
        estimate[NUM_POSITIONS + 6 :] = v_joints
        return {
            "nominal": nominal,
            "covariance": ekf.P.ravel().copy(),
            "memory": ekf.MemoryVector(),
            "estimate": estimate,
            "innovation": ekf.innovation.ravel().copy(),
            "leg_status": np.array(ekf.leg_status, dtype=float),
            "status": np.array(
                [ekf.rejected_imu, ekf.rejected_encoders, ekf.gated, 0.0 if accepted else 1.0, ekf.relinearized]
            ),
        }

    def RunStatistics(self, context) -> dict:
        """The run's estimator counts for the metrics, from the estimator_status state in this (its own) context."""
        status = context.get_discrete_state(self._status).value()
        return {"est_gated_updates": int(status[2]), "est_relinearized_footholds": int(status[4])}

    def _Update(self, context, discrete_state):
        ekf = self._ekf
        ekf.Load(
            context.get_discrete_state(self._nominal).value(),
            context.get_discrete_state(self._covariance).value(),
            context.get_discrete_state(self._memory).value(),
        )
        accepted = ekf.Predict(self._f.Eval(context), self._omega.Eval(context), self.period)
        q_joints = self._q_joints.Eval(context)
        v_joints = self._v_joints.Eval(context)
        encoders_before = ekf.rejected_encoders
        ekf.Update(q_joints, self._contact.Eval(context))
        accepted = accepted and ekf.rejected_encoders == encoders_before
        # The joints of the estimate hold their last good sample when the encoders are rejected.
        previous = context.get_discrete_state(self._estimate).value()
        good = np.isfinite(q_joints) & (np.abs(q_joints) <= self.parameters.max_joint_angle) & np.isfinite(v_joints)
        q_out = np.where(good, q_joints, previous[7:NUM_POSITIONS])
        v_out = np.where(good, v_joints, previous[NUM_POSITIONS + 6 :])
        self._Store(discrete_state, q_out, v_out, ekf.last_imu[3:], accepted=accepted)


class GroundTruthEstimator(LeafSystem):
    """The simulator's true state passed through, with the estimator's outputs, for A/B comparisons.

    .. pydrake_system::

        name: GroundTruthEstimator
        input_ports:
        - state
        output_ports:
        - state_estimated
        - covariance
        - innovation
        - leg_status
        - estimator_status

    `state_estimated` equals `state` (direct feedthrough, no delay); the other outputs are zero.
    """

    def __init__(self):
        super().__init__()
        n = NUM_POSITIONS + NUM_VELOCITIES
        self._state = self.DeclareVectorInputPort("state", n)
        self.DeclareVectorOutputPort(
            "state_estimated", n, lambda context, out: out.SetFromVector(self._state.Eval(context))
        )
        for name, size in (
            ("covariance", NUM_ERROR_STATES**2),
            ("innovation", 3 * NUM_LEGS),
            ("leg_status", NUM_LEGS),
            ("estimator_status", STATUS_SIZE),
        ):
            self.DeclareVectorOutputPort(
                name, size, lambda context, out: out.SetZero(), prerequisites_of_calc={self.nothing_ticket()}
            )
