"""Algorithm 1: strict priorities, least squares for conflicting tasks, and SO(3) orientation errors."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RotationMatrix

from hosc.control.task_kernels import quaternion_error
from hosc.control.task_prioritization import OrientationError, PrioritizeTasks, TaskTerms
from hosc.linalg import complete_qr
from hosc.scenario import load_scenario

N = 18


def _random_task(rng, rows):
    return TaskTerms(rng.normal(size=(rows, N)), rng.normal(size=rows), rng.normal(size=rows))


@pytest.mark.parametrize("seed", range(5))
def test_lower_tasks_never_change_the_acceleration_of_higher_ones(seed):
    rng = np.random.default_rng(seed)
    # 12 + 3 + 3 = 18 rows: every task is feasible on its own freedom.
    tasks = [_random_task(rng, 12), _random_task(rng, 3), _random_task(rng, 3)]
    full = PrioritizeTasks(tasks, N)
    for k in range(1, len(tasks) + 1):
        partial = PrioritizeTasks(tasks[:k], N)
        for task in tasks[:k]:
            np.testing.assert_allclose(task.J @ partial.qdd + task.Jdot_v, task.r_dd_desired, atol=1e-9)
    for task in tasks:
        np.testing.assert_allclose(task.J @ full.qdd + task.Jdot_v, task.r_dd_desired, atol=1e-9)
    assert full.ranks == [12, 3, 3]
    assert full.null_space_dims == [6, 3, 0]


def test_a_conflicting_lower_task_is_met_in_least_squares_and_the_higher_one_exactly():
    rng = np.random.default_rng(42)
    high = _random_task(rng, 12)
    # The low task asks 10 rows of its own and 4 rows that repeat high's rows with other targets.
    low_J = np.vstack([rng.normal(size=(10, N)), high.J[:4]])
    low = TaskTerms(low_J, np.zeros(14), rng.normal(size=14))
    result = PrioritizeTasks([high, low], N)
    np.testing.assert_allclose(high.J @ result.qdd + high.Jdot_v, high.r_dd_desired, atol=1e-9)
    # Least squares over the null space of the high task: no other acceleration that keeps the high task
    # exact does better on the low one.
    _, _, Vt = np.linalg.svd(high.J)
    Z = Vt[12:].T
    best = np.linalg.lstsq(low.J @ Z, low.r_dd_desired - low.J @ result.qdd, rcond=None)[0]
    np.testing.assert_allclose(best, 0.0, atol=1e-9)
    assert result.residuals[1] > 0.1  # really in conflict
    for _ in range(20):
        other = result.qdd + Z @ rng.normal(size=Z.shape[1]) * 0.1
        assert np.linalg.norm(low.J @ other - low.r_dd_desired) >= result.residuals[1] - 1e-12


def test_tasks_beyond_the_available_freedom_get_nothing():
    rng = np.random.default_rng(1)
    tasks = [_random_task(rng, 18), _random_task(rng, 3)]
    result = PrioritizeTasks(tasks, N)
    assert result.ranks == [18, 0]
    np.testing.assert_allclose(tasks[0].J @ result.qdd + tasks[0].Jdot_v, tasks[0].r_dd_desired, atol=1e-9)


def test_singular_directions_below_the_tolerance_are_ignored():
    J = np.zeros((3, N))
    J[0, 0] = 1.0
    J[1, 0] = 1.0 + 1e-12  # a second row that is numerically the first one
    J[2, 1] = 1.0
    task = TaskTerms(J, np.zeros(3), np.array([1.0, 1.0, 2.0]))
    result = PrioritizeTasks([task], N)
    assert result.ranks == [2]
    assert np.all(np.isfinite(result.qdd)) and np.abs(result.qdd).max() < 10


@pytest.mark.parametrize("angle", [0.0, 0.3, 2.0, 3.1])
def test_orientation_error_is_the_rotation_vector_on_so3(angle):
    rng = np.random.default_rng(int(angle * 10))
    R = RotationMatrix(Quaternion(_unit(rng)))
    axis = _unit(rng, 3)
    R_des = RotationMatrix(AngleAxis(angle, axis)) @ R
    np.testing.assert_allclose(OrientationError(R_des, R), angle * axis, atol=1e-9)
    # The quaternion's sign does not matter (q and -q are the same rotation).
    quaternion = R_des.ToQuaternion().wxyz()
    flipped = RotationMatrix(Quaternion(-quaternion))
    np.testing.assert_allclose(OrientationError(flipped, R), angle * axis, atol=1e-9)
    # The compiled quaternion version that the orientation task's rows use is the same map.
    np.testing.assert_allclose(quaternion_error(-quaternion, R.ToQuaternion().wxyz()), angle * axis, atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_a_precomputed_qr_of_the_first_task_gives_the_same_acceleration(seed):
    rng = np.random.default_rng(50 + seed)
    tasks = [_random_task(rng, 12), _random_task(rng, 3), _random_task(rng, 2)]
    plain = PrioritizeTasks(tasks, N)
    shortcut = PrioritizeTasks(tasks, N, first_task_qr=complete_qr(tasks[0].J.T))
    np.testing.assert_allclose(shortcut.qdd, plain.qdd, atol=1e-9)
    assert shortcut.ranks == plain.ranks and shortcut.null_space_dims == plain.null_space_dims


def _unit(rng, n=4):
    x = rng.normal(size=n)
    return x / np.linalg.norm(x)


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "{controller: {tasks: [{name: support}, {name: base_position, kp: -1}]}}",
            r"controller\.tasks\[1\]\.kp=-1\.0 is out of range; allowed: 0\.0 <= controller\.tasks\[1\]\.kp",
        ),
        (
            "{controller: {tasks: [{name: support}, {name: base_height}]}}",
            r"controller\.tasks\[1\]\.name='base_height' is not allowed; allowed: support, base_position, "
            r"com_position, swing_foot, base_orientation, joint_posture",
        ),
        (
            "{controller: {tasks: [{name: base_position}]}}",
            r"controller\.tasks\[0\]\.name='base_position': the support constraints must be the first task",
        ),
        (
            "{controller: {projection: lu}}",
            r"controller\.projection='lu' is not allowed; allowed: osc, qr, direct",
        ),
        (
            "{plan: {lift_legs: [LF, XX]}}",
            r"plan\.lift_legs\[1\]='XX' is not allowed; allowed: LF, RF, LH, RH",
        ),
        (
            "{plan: {lift_legs: [LF+XX]}}",
            r"plan\.lift_legs\[0\]='LF\+XX' is not allowed; allowed: LF, RF, LH, RH, or two legs joined by '\+' "
            r"\(e\.g\. LF\+RH\)",
        ),
        (
            "{plan: {lift_legs: [RH, LF+LF]}}",
            r"plan\.lift_legs\[1\]='LF\+LF' is out of range; allowed: one leg or two different legs joined by '\+' "
            r"\(e\.g\. LF\+RH\), so that at least two feet stay on the ground",
        ),
        (
            "{plan: {lift_legs: [LF+RF+LH]}}",
            r"plan\.lift_legs\[0\]='LF\+RF\+LH' is out of range; allowed: one leg or two different legs",
        ),
    ],
)
def test_bad_controller_settings_are_rejected_naming_the_field(text, message):
    with pytest.raises(ValueError, match=message):
        load_scenario(scenario_name="Balance", scenario_text=text)
