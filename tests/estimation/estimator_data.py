"""Synthetic sensor data for the state estimator's tests: a known trajectory, the filter's own noise model.

The base sways smoothly (a few centimetres, a few degrees, incommensurate frequencies, so that the motion
excites every observable direction) above four footholds fixed on the ground. The IMU sees the exact specific
force and angular rate plus white noise and random-walk biases; the encoders see the joint angles that put each
foot on its foothold, displaced by the kinematic noise sigma_s and with encoder noise sigma_alpha added. So the
data follow exactly the model the filter assumes, which is what a consistency (NEES) test needs.
"""

import dataclasses as dc

import numpy as np
from pydrake.math import RollPitchYaw

from hosc.estimation.state_estimator import GRAVITY, EkfParameters, LeggedEkf, So3Exp
from hosc.model.leg_kinematics import leg_inverse_kinematics
from hosc.model.naming import LEGS

FOOTHOLDS = np.array([[0.25, 0.185, 0.0], [0.25, -0.185, 0.0], [-0.25, 0.185, 0.0], [-0.25, -0.185, 0.0]])
BASE_HEIGHT = 0.30
_FREQUENCIES = 2 * np.pi * np.array([0.5, 0.37, 0.29])


def TrueMotion(t: float, *, moving: bool = True, amplitude=0.02, angle_deg=3.0):
    """(r, v, a, R, omega_B) of the base at time t."""
    if not moving:
        return np.array([0.0, 0.0, BASE_HEIGHT]), np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3)
    w = _FREQUENCIES
    angle = np.radians(angle_deg)
    r = np.array([0.0, 0.0, BASE_HEIGHT]) + amplitude * np.sin(w * t)
    v = amplitude * w * np.cos(w * t)
    a = -amplitude * w**2 * np.sin(w * t)

    def attitude(time):
        return RollPitchYaw(angle * np.sin(w[::-1] * time + 0.3)).ToRotationMatrix().matrix()

    R = attitude(t)
    h = 1e-5
    dR = (attitude(t + h) - attitude(t - h)) / (2 * h)
    W = R.T @ dR
    return r, v, a, R, np.array([W[2, 1], W[0, 2], W[1, 0]])


@dc.dataclass
class Sample:
    t: float
    r: np.ndarray
    v: np.ndarray
    R: np.ndarray
    b_f: np.ndarray
    b_w: np.ndarray
    f_tilde: np.ndarray
    omega_tilde: np.ndarray
    q_joints: np.ndarray


def MakeData(duration, dt, seed, parameters: EkfParameters, *, moving=True, foot_offset=None) -> list[Sample]:
    """Samples at 0, dt, ... duration. foot_offset(t) -> (4, 3) displaces the true footholds (a slip)."""
    rng = np.random.default_rng(seed)
    p = parameters
    b_f = rng.normal(0.0, p.initial_accelerometer_bias_std, 3)
    b_w = rng.normal(0.0, p.initial_gyro_bias_std, 3)
    samples = []
    for k in range(int(round(duration / dt)) + 1):
        t = k * dt
        r, v, a, R, omega = TrueMotion(t, moving=moving)
        feet = FOOTHOLDS + (foot_offset(t) if foot_offset is not None else 0.0)
        measured_feet = feet + rng.normal(0.0, p.kinematic_noise, (4, 3))
        q = np.concatenate([leg_inverse_kinematics(leg, R.T @ (measured_feet[i] - r)) for i, leg in enumerate(LEGS)])
        samples.append(
            Sample(
                t=t,
                r=r,
                v=v,
                R=R,
                b_f=b_f.copy(),
                b_w=b_w.copy(),
                f_tilde=R.T @ (a - GRAVITY) + b_f + rng.normal(0.0, p.accelerometer_noise_density / np.sqrt(dt), 3),
                omega_tilde=omega + b_w + rng.normal(0.0, p.gyro_noise_density / np.sqrt(dt), 3),
                q_joints=q + rng.normal(0.0, p.encoder_noise, 12),
            )
        )
        b_f = b_f + rng.normal(0.0, p.accelerometer_bias_random_walk * np.sqrt(dt), 3)
        b_w = b_w + rng.normal(0.0, p.gyro_bias_random_walk * np.sqrt(dt), 3)
    return samples


def StartFilter(first: Sample, parameters: EkfParameters, *, initial_error_seed=None) -> LeggedEkf:
    """A filter at the first sample's pose, or at a pose drawn from its initial covariance around it."""
    ekf = LeggedEkf(parameters)
    r, v, R = first.r, first.v, first.R
    if initial_error_seed is not None:
        rng = np.random.default_rng(initial_error_seed)
        r = r + rng.normal(0.0, parameters.initial_position_std, 3)
        v = v + rng.normal(0.0, parameters.initial_velocity_std, 3)
        R = R @ So3Exp(rng.normal(0.0, parameters.initial_attitude_std, 3))
    ekf.Reset(r, v, R, first.q_joints, np.ones(4))
    return ekf
