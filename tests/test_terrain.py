"""The terrain's analytic queries agree with the simulated geometry."""

import numpy as np
import pytest
from pydrake.multibody.plant import CoulombFriction

from hosc.diagrams.station import MakeStarlethStation
from hosc.model.naming import FEET
from hosc.model.terrain import Terrain
from hosc.scenario import Scenario, TerrainConfig


def _station(kind, radius=0.27, friction=0.8):
    scenario = Scenario(terrain=TerrainConfig(kind=kind, stem_radius=radius, friction=friction))
    return MakeStarlethStation(scenario)


@pytest.mark.parametrize("kind, radius", [("flat", 0.27), ("stem", 0.27), ("stem", 0.4)])
def test_signed_distance_and_normal_match_scene_graph(kind, radius):
    station, plant, scene_graph, terrain = _station(kind, radius)
    context = station.CreateDefaultContext()
    query = station.GetOutputPort("query_object").Eval(context)
    inspector = query.inspector()
    scene = plant.GetModelInstanceByName("tree_stem" if kind == "stem" else "flat_ground")
    body = plant.GetBodyByName("stem" if kind == "stem" else "ground", scene)
    (geometry,) = plant.GetCollisionGeometriesForBody(body)
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = np.array([rng.uniform(-0.5, 2.0), rng.uniform(-0.15, 0.15), rng.uniform(0.01, 0.3)])
        distances = {d.id_G: d for d in query.ComputeSignedDistanceToPoint(p, threshold=10.0)}
        result = distances[geometry]
        assert result.distance == pytest.approx(terrain.signed_distance(p), abs=1e-9)
        closest, normal = terrain.closest_point(p)
        np.testing.assert_allclose(result.grad_W, normal, atol=1e-9)
        assert inspector.GetName(geometry).endswith("stem" if kind == "stem" else "ground")
        np.testing.assert_allclose(terrain.signed_distance(closest), 0.0, atol=1e-12)


def test_stem_surface_is_inclined_about_40_degrees_under_the_nominal_feet():
    terrain = Terrain(TerrainConfig(kind="stem", stem_radius=0.27))
    _, _, normal = terrain.sphere_resting_point(0.25, 0.185, 0.015)
    assert np.rad2deg(np.arccos(normal[2])) == pytest.approx(40.0, abs=1.0)
    assert terrain.height(0.0, 0.0) == 0.0
    np.testing.assert_allclose(terrain.normal(0.0, 0.1) @ terrain.normal(0.0, 0.1), 1.0)


def test_terrain_friction_is_set_on_both_feet_and_terrain():
    station, plant, scene_graph, _ = _station("stem", friction=0.63)
    inspector = scene_graph.model_inspector()
    bodies = [plant.GetFrameByName(foot).body() for foot in FEET]
    bodies.append(plant.GetBodyByName("stem"))
    for body in bodies:
        for geometry in plant.GetCollisionGeometriesForBody(body):
            friction = inspector.GetProximityProperties(geometry).GetProperty("material", "coulomb_friction")
            assert isinstance(friction, CoulombFriction)
            assert friction.dynamic_friction() == pytest.approx(0.63)
            assert friction.static_friction() == pytest.approx(0.63)


def test_a_foot_beside_the_stem_is_rejected():
    terrain = Terrain(TerrainConfig(kind="stem", stem_radius=0.27))
    with pytest.raises(
        ValueError,
        match=r"a foot at y=0\.400 m cannot rest on a stem of radius "
        r"0\.270 m",
    ):
        terrain.sphere_resting_point(0.0, 0.4, 0.015)
