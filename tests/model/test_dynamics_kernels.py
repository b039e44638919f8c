"""The compiled M(q) and b(q, v) + g(q) against Drake's on sampled states."""

import numpy as np
import pytest

from hosc.model import dynamics_kernels
from hosc.model.naming import NUM_POSITIONS, NUM_VELOCITIES
from hosc.model.robot_model import RobotModel

# Rounding: M's entries are at most about 25 kg m^2 and h's about 250 N here; 1e-12 of either is some thousand
# times double precision's resolution, and far below any effect on a torque.
M_TOLERANCE = 1e-12 * 25
H_TOLERANCE = 1e-12 * 250


def _states(rng, n):
    for _ in range(n):
        q = np.zeros(NUM_POSITIONS)
        q[:4] = rng.normal(size=4) * rng.uniform(0.5, 2.0)  # not normalized: the kernel normalizes it
        q[4:7] = rng.normal(size=3)
        q[7:] = rng.uniform(-1.5, 1.5, NUM_POSITIONS - 7)
        yield q, 2.0 * rng.normal(size=NUM_VELOCITIES)


def _compare(model, rng, n=30):
    tree = dynamics_kernels.MakeTreeParameters(model.plant, model.context).arrays()
    M, h = np.zeros((NUM_VELOCITIES, NUM_VELOCITIES)), np.zeros(NUM_VELOCITIES)
    for q, v in _states(rng, n):
        dynamics_kernels.mass_matrix_and_bias_into(q, v, tree, M, h)
        model.SetState(q, v)
        np.testing.assert_allclose(M, model.CalcMassMatrix(), rtol=0, atol=M_TOLERANCE)
        np.testing.assert_allclose(h, model.CalcCoriolisTerm() + model.CalcGravityTerm(), rtol=0, atol=H_TOLERANCE)


@pytest.mark.parametrize("mass_scale", [1.0, 1.1])
def test_the_compiled_dynamics_match_drake(mass_scale):
    _compare(RobotModel(mass_scale=mass_scale), np.random.default_rng(3))


def test_the_compiled_dynamics_carry_the_actuators_reflected_inertia():
    # StarlETH's file has none; set one per actuator in the model's context, as a drive's rotor would add.
    model = RobotModel()
    for k, index in enumerate(model.plant.GetJointActuatorIndices()):
        actuator = model.plant.get_joint_actuator(index)
        actuator.SetRotorInertia(model.context, 1e-5 * (k + 1))
        actuator.SetGearRatio(model.context, 50.0)
    _compare(model, np.random.default_rng(4), n=5)


def test_the_compiled_dynamics_reject_other_joint_types():
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import PrismaticJoint, SpatialInertia

    plant = MultibodyPlant(0.0)
    base = plant.AddRigidBody("base", SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1))
    slider = plant.AddRigidBody("slider", SpatialInertia.SolidBoxWithMass(1.0, 0.1, 0.1, 0.1))
    plant.AddJoint(PrismaticJoint("rail", base.body_frame(), slider.body_frame(), [1.0, 0.0, 0.0]))
    plant.Finalize()
    with pytest.raises(ValueError, match="joint 'rail' of type 'prismatic' is not supported"):
        dynamics_kernels.MakeTreeParameters(plant, plant.CreateDefaultContext())


def test_the_compiled_dynamics_match_drake_on_a_tree_with_welds_offset_frames_and_oblique_axes():
    # StarlETH's file has none of these: rotated joint frames on both bodies, axes off the coordinate axes, bodies
    # welded to others (merged into them) and inertias off their frames' origins and axes.
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import FixedOffsetFrame, RevoluteJoint, RotationalInertia, SpatialInertia, WeldJoint

    rng = np.random.default_rng(7)

    def pose():
        return RigidTransform(RollPitchYaw(rng.uniform(-np.pi, np.pi, 3)), rng.normal(scale=0.2, size=3))

    def inertia():
        # Principal moments that satisfy the triangle inequality, about axes rotated at random, off the origin.
        a, b, c = rng.uniform(0.01, 0.05, 3)
        central = RotationalInertia(b + c, a + c, a + b).ReExpress(
            RollPitchYaw(rng.uniform(-np.pi, np.pi, 3)).ToRotationMatrix()
        )
        return SpatialInertia.MakeFromCentralInertia(rng.uniform(0.2, 3.0), rng.normal(scale=0.05, size=3), central)

    plant = MultibodyPlant(0.0)
    bodies = [plant.AddRigidBody("base", inertia())]
    for k in range(5):
        body = plant.AddRigidBody(f"link{k}", inertia())
        parent = bodies[rng.integers(len(bodies))]
        on_parent = plant.AddFrame(FixedOffsetFrame(f"F{k}", parent.body_frame(), pose()))
        on_child = plant.AddFrame(FixedOffsetFrame(f"M{k}", body.body_frame(), pose()))
        axis = rng.normal(size=3)
        plant.AddJoint(RevoluteJoint(f"joint{k}", on_parent, on_child, axis / np.linalg.norm(axis)))
        bodies.append(body)
        if k in (1, 3):  # a body welded to this one, which later joints may hang from
            welded = plant.AddRigidBody(f"welded{k}", inertia())
            plant.AddJoint(WeldJoint(f"weld{k}", body.body_frame(), welded.body_frame(), pose()))
            bodies.append(welded)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    tree = dynamics_kernels.MakeTreeParameters(plant, context).arrays()
    nq, nv = plant.num_positions(), plant.num_velocities()
    M, h = np.zeros((nv, nv)), np.zeros(nv)
    for _ in range(20):
        q = np.concatenate([rng.normal(size=4), rng.normal(size=3), rng.uniform(-2, 2, nq - 7)])
        v = rng.normal(size=nv)
        dynamics_kernels.mass_matrix_and_bias_into(q, v, tree, M, h)
        q[:4] /= np.linalg.norm(q[:4])
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        np.testing.assert_allclose(M, plant.CalcMassMatrix(context), rtol=0, atol=1e-12)
        expected = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
        np.testing.assert_allclose(h, expected, rtol=0, atol=1e-11)
