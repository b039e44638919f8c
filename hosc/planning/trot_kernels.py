"""The trot's references at a time, compiled (numba, cached on disk), from the trot's state.

The planner's references are evaluated for the controller at every tick and for the loggers, the run monitor and
the actuators in between (about 1000 times a simulated second); in Python that was some 450 us a time.
"""

import math

from numba import njit

from hosc.planning.reference_kernels import (
    BASE_START,
    FEET_START,
    SUPPORT_START,
    TRANSITION_START,
    attitude_into,
    swing_into,
)

# Phases of the trot (the state's PHASE entry).
SETTLE, TRANSITION, SWING, STAND = 0, 1, 2, 3
# The diagonal pairs' legs, as indices into LEGS (LF, RF, LH, RH) and as load_transition's bitmasks.
PAIR_LEGS = ((0, 3), (1, 2))
PAIR_MASKS = (float(1 << 0 | 1 << 3), float(1 << 1 | 1 << 2))

# The trot's discrete state: its phase (SETTLE, TRANSITION, SWING or STAND); the pair that swings in this swing, or
# next after this transition; in a transition the pair that landed just before it (-1: none); the phase's start and
# end [s]; the base reference (x, y, z [m], yaw [rad]); the commanded velocity in effect (forward, lateral [m/s]
# along the heading, yaw rate [rad/s]); the distance it has covered [m]; whether it is stopping; the feet at rest
# (4 x 3: the support feet where they landed, the swing feet where they lifted off); the swing feet's footholds
# (4 x 3); the steps the workspace shortened; the updates whose velocity command was not finite, and those whose
# command was beyond the trot's limits; the estimate's height above the terrain model where the feet rest (the mean
# over the feet of their estimated height less the terrain's under them) [m].
PHASE, PAIR, LANDED, T0, T1 = 0, 1, 2, 3, 4
BASE = 5
VELOCITY = 9
TRAVELLED = 12
STOPPING = 13
FEET = 14
TARGETS = 26
SHORTENED = 38
COMMAND_NOT_FINITE = 39
COMMAND_LIMITED = 40
GROUND_OFFSET = 41
STATE_SIZE = 42


@njit(cache=True)
def trot_references_into(t, state, step_height, touchdown_depth, out):
    """Writes [support_state; base_references; swing_foot_references; load_transition] at time t into out."""
    out[:] = 0.0
    phase, pair = int(state[PHASE]), int(state[PAIR])
    t0, t1 = state[T0], state[T1]
    for f in range(4):
        out[SUPPORT_START + f] = 1.0
        for c in range(3):
            out[FEET_START + 9 * f + c] = state[FEET + 3 * f + c]
    if phase == SWING:
        for leg in PAIR_LEGS[pair]:
            out[SUPPORT_START + leg] = 0.0
            swing_into(
                t - t0,
                t1 - t0,
                state[FEET + 3 * leg : FEET + 3 * leg + 3],
                state[TARGETS + 3 * leg : TARGETS + 3 * leg + 3],
                step_height,
                touchdown_depth,
                out[FEET_START + 9 * leg : FEET_START + 9 * leg + 9],
            )
    yaw = state[BASE + 3]
    forward, lateral, yaw_rate = state[VELOCITY], state[VELOCITY + 1], state[VELOCITY + 2]
    c, s = math.cos(yaw), math.sin(yaw)
    base = out[BASE_START : BASE_START + 19]
    base[0], base[1], base[2] = state[BASE], state[BASE + 1], state[BASE + 2]
    base[3], base[4] = c * forward - s * lateral, s * forward + c * lateral
    attitude_into(yaw, 0.0, 0.0, (yaw_rate, 0.0, 0.0), (0.0, 0.0, 0.0), base)
    if phase == TRANSITION:
        # Eq. (33) blended by the elapsed time (r_0 = r_1), from the pair that landed to the next.
        transition = out[TRANSITION_START : TRANSITION_START + 9]
        for k in range(3):
            transition[k] = base[k]
            transition[3 + k] = base[k]
        landed = int(state[LANDED])
        transition[6] = PAIR_MASKS[landed] if landed >= 0 else 0.0
        transition[7] = PAIR_MASKS[pair] if pair >= 0 else 0.0
        transition[8] = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
