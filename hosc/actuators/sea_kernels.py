"""The series elastic actuators' drive step (hosc.actuators.sea.SeaDriveLoops.Step) as compiled code (numba).

The bank runs at the drive rate (1 kHz), so in a simulation it is called more often than anything else in
Python; the numpy form spends most of its time in per-call overhead of a dozen 12-vector operations and three
block-diagonal products. Here the joints are looped over with their own 4 x 4 LQG matrices instead. Same model
and same arithmetic per joint (tested against SeaDriveLoops.StepReference to 1e-12).
"""

import collections

import numpy as np
from numba import njit

# A joint's drive mode, by its index in JOINT_MODES.
JOINT_MODES = ("torque", "position", "cascaded", "freeze", "disable")
MODE_TORQUE, MODE_POSITION, MODE_CASCADED, MODE_FREEZE, MODE_DISABLE = range(len(JOINT_MODES))
# What a drive reports as tau_measured. `deflection`: the spring's torque k (phi_g - q) from its two quantized
# encoders at the drive's sample, what a series elastic actuator measures. For experiments on what the
# controller is blind to: `spring_and_damper`, the spring's and its damper's torque k (phi_g - q) + d (phi_g_dot -
# q_dot) at the sample, exact; `applied`, the torque the spring and damper apply to the joint until the next drive
# step (an ideal sensor one drive period ahead of the real one). The drive's own torque loop always runs on the
# deflection.
TORQUE_SENSORS = ("deflection", "spring_and_damper", "applied")
SENSOR_DEFLECTION, SENSOR_SPRING_AND_DAMPER, SENSOR_APPLIED = range(len(TORQUE_SENSORS))


# The rows of drive_step's per-joint parameter array, by name (as SeaDriveLoops' attributes, with a leading _).
PARAMETER_NAMES = (
    "k",
    "d",
    "J_g",
    "b_g",
    "T_v",
    "omega_max",
    "tau_max",
    "K_tau",
    "res_q",
    "res_g",
    "kp_cascade",
    "kd_cascade",
)
(
    _K,
    _D,
    _J_G,
    _B_G,
    _T_V,
    _OMEGA_MAX,
    _TAU_MAX,
    _K_TAU,
    _RES_Q,
    _RES_G,
    _KP_CASCADE,
    _KD_CASCADE,
) = range(len(PARAMETER_NAMES))


# The joints' commands, one entry per joint: torque, angle and rate, and the JOINT_MODES index (as floats, rounded,
# or integers).
DriveCommand = collections.namedtuple("DriveCommand", ["tau", "q", "v", "mode"])
# The bank's constants: the drive period [s], what tau_measured reports (SENSOR_DEFLECTION, SENSOR_SPRING_AND_DAMPER,
# SENSOR_APPLIED), the parameters (len(PARAMETER_NAMES), n): k, d, J_g, b_g, T_v, omega_max, tau_max, K_tau, the
# encoders' resolutions res_q and res_g, kp_cascade, kd_cascade; and designs (n, 4, 8): each joint's LQG design
# [A | B | K | L] with A 4 x 4, B and K as columns, L 4 x 2.
DriveDesign = collections.namedtuple("DriveDesign", ["period", "sensor", "parameters", "designs"])


@njit(cache=True)
def drive_step(joint_state, command, gear, x_hat, design):
    """(gear, x_hat, tau_spring, tau_measured) after one drive period; see SeaDriveLoops.Step.

    joint_state [q; q_dot] (2 n); the rest as drive_step_into's. New arrays, for callers outside a
    simulation's 1 kHz loop (the CAN drive nodes, the tests)."""
    n = command[0].shape[0]
    layout = np.empty((2, n), dtype=np.int64)
    for i in range(n):
        layout[0, i], layout[1, i] = i, n + i
    drive = np.concatenate((gear, x_hat))
    new_drive, tau_spring, tau_measured = np.empty(8 * n), np.empty(n), np.empty(n)
    drive_step_into(joint_state, layout, command, drive, design, new_drive, tau_spring, tau_measured)
    return new_drive[: 4 * n].copy(), new_drive[4 * n :].copy(), tau_spring, tau_measured


@njit(cache=True)
def drive_step_into(joint_state, layout, command, drive, design, new_drive, tau_spring, tau_measured):
    """One drive period from drive = [gear (4 n); x_hat (4 n)], written into new_drive (the same, after it),
    tau_spring and tau_measured (n each), none of which may overlap drive (it is read after they are written);
    see SeaDriveLoops.Step.

    joint_state holds joint i's angle at layout[0, i] and its rate at layout[1, i] (the plant's whole state, read
    where it is); command: the DriveCommand; design: the bank's DriveDesign. Written in place, on the plant's
    state where it is and with the parameters packed, because the bank calls it 1000 times a simulated second,
    where numba's per-call work shows: it checks the type of each argument (with the parameters and designs as 18
    separate arguments the call from Python cost about 9 us, packed about 4 us, FlatWalk's states) and boxes each
    array it returns (a numba function returning four 12-vectors took 2.3-2.9 us a call). With the selection of
    the joints' state, the returned arrays and one state group fewer gone, the bank's update
    (SeaActuatorBank._Update timed over 2 s of FlatWalk) took 28 us (median) instead of 38 us (2-core machine, both
    cores busy with other simulations)."""
    command, design = DriveCommand(*command), DriveDesign(*design)  # named, whether passed named or as tuples
    tau_des, q_des, v_des, mode = command.tau, command.q, command.v, command.mode
    period, sensor, parameters, designs = design.period, design.sensor, design.parameters, design.designs
    n = tau_des.shape[0]
    k, d, J_g, b_g, T_v = parameters[_K], parameters[_D], parameters[_J_G], parameters[_B_G], parameters[_T_V]
    omega_max, tau_max, K_tau = parameters[_OMEGA_MAX], parameters[_TAU_MAX], parameters[_K_TAU]
    res_q, res_g = parameters[_RES_Q], parameters[_RES_G]
    kp_cascade, kd_cascade = parameters[_KP_CASCADE], parameters[_KD_CASCADE]
    A = designs[:, :, 0:4]
    B = designs[:, :, 4]
    K = designs[:, :, 5]
    L = designs[:, :, 6:8]
    h = period
    x_ref = np.empty(4)
    x_pred = np.empty(4)
    for i in range(n):
        q_i, qd_i = joint_state[layout[0, i]], joint_state[layout[1, i]]
        phi, phid, u_prev = drive[i], drive[n + i], drive[2 * n + i]
        # Encoders and the spring-deflection torque sensor.
        q_meas = np.rint(q_i / res_q[i]) * res_q[i]
        phi_meas = np.rint(phi / res_g[i]) * res_g[i]
        tau_meas = k[i] * (phi_meas - q_meas)
        # Steady-state Kalman filter: predict with the last command, correct with [q_meas, phi_meas].
        for a in range(4):
            s = 0.0
            for b in range(4):
                s += A[i, a, b] * drive[4 * n + 4 * i + b]
            x_pred[a] = s + B[i, a] * u_prev
        innovation_q = q_meas - x_pred[0]
        innovation_g = phi_meas - x_pred[2]
        for a in range(4):
            new_drive[4 * n + 4 * i + a] = x_pred[a] + (L[i, a, 0] * innovation_q + L[i, a, 1] * innovation_g)
        # The mode's gear-velocity command.
        m = int(np.rint(mode[i]))
        u = 0.0
        if m == MODE_TORQUE:
            u = qd_i + K_tau[i] * (tau_des[i] - tau_meas)
        elif m == MODE_POSITION:
            x_ref[0], x_ref[1], x_ref[2], x_ref[3] = q_des[i], v_des[i], q_des[i] + tau_des[i] / k[i], v_des[i]
            s = 0.0
            for a in range(4):
                s += K[i, a] * (new_drive[4 * n + 4 * i + a] - x_ref[a])
            u = v_des[i] - s
        elif m == MODE_CASCADED:
            tau_ref = kp_cascade[i] * (q_des[i] - q_meas) + kd_cascade[i] * (v_des[i] - qd_i) + tau_des[i]
            u = qd_i + K_tau[i] * (tau_ref - tau_meas)
        u = min(max(u, -omega_max[i]), omega_max[i])
        # Gear side: the velocity loop, limited by the motor's torque; a disabled drive leaves it to the spring.
        tau_s = k[i] * (phi - q_i) + d[i] * (phid - qd_i)
        acceleration = (u - phid) / T_v[i]
        motor_torque = min(max(J_g[i] * acceleration + b_g[i] * phid + tau_s, -tau_max[i]), tau_max[i])
        if m == MODE_DISABLE:
            motor_torque = 0.0
        acceleration = (motor_torque - b_g[i] * phid - tau_s) / J_g[i]
        phid = phid + h * acceleration
        phi = phi + h * phid
        if m == MODE_DISABLE:
            u = phid
        new_drive[i], new_drive[n + i], new_drive[2 * n + i], new_drive[3 * n + i] = phi, phid, u, motor_torque
        tau_spring[i] = k[i] * (phi - q_i) + d[i] * (phid - qd_i)
        if sensor == SENSOR_SPRING_AND_DAMPER:  # at the sample, exact
            tau_measured[i] = k[i] * (drive[i] - q_i) + d[i] * (drive[n + i] - qd_i)
        elif sensor == SENSOR_APPLIED:
            tau_measured[i] = tau_spring[i]
        else:
            tau_measured[i] = tau_meas
