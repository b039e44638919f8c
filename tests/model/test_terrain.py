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


@pytest.mark.parametrize("kind", ["slope", "steps", "rough"])
def test_box_terrains_queries_match_scene_graph(kind):
    """Heights, closest points, normals and resting feet of the union of boxes against Drake's distance queries on
    the simulated geometry."""
    station, plant, scene_graph, terrain = _station(kind)
    context = station.CreateDefaultContext()
    query = station.GetOutputPort("query_object").Eval(context)
    scene = plant.GetModelInstanceByName(kind)
    ids = {g for b in plant.GetBodyIndices(scene) for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))}
    assert len(ids) == len(terrain.boxes)

    def nearest(p):
        return min(
            (d for d in query.ComputeSignedDistanceToPoint(p, threshold=10.0) if d.id_G in ids),
            key=lambda d: d.distance,
        )

    rng = np.random.default_rng(4)
    for _ in range(60):
        x, y = rng.uniform(-0.5, 2.5), rng.uniform(-0.5, 0.5)
        h = terrain.height(x, y)
        # The height is on the surface: just above it outside every box, just below it inside one.
        assert terrain.signed_distance(np.array([x, y, h])) == pytest.approx(0.0, abs=1e-12)
        assert nearest(np.array([x, y, h + 1e-6])).distance > 0.0
        assert nearest(np.array([x, y, h - 1e-6])).distance < 0.0
        p = np.array([x, y, h + rng.uniform(0.005, 0.2)])
        result = nearest(p)
        assert terrain.signed_distance(p) == pytest.approx(result.distance, abs=1e-12)
        closest, normal = terrain.closest_point(p)
        np.testing.assert_allclose(normal, result.grad_W, atol=1e-12)
        centre, contact, contact_normal = terrain.sphere_resting_point(x, y, 0.015)
        np.testing.assert_allclose(centre[:2], [x, y], atol=0)
        assert nearest(centre).distance == pytest.approx(0.015, abs=1e-10)
        assert nearest(centre - [0, 0, 1e-6]).distance < 0.015
        np.testing.assert_allclose(contact + 0.015 * contact_normal, centre, atol=1e-10)


@pytest.mark.parametrize("kind", ["slope", "steps", "rough"])
def test_the_compiled_nearest_box_is_the_numpy_reference(kind):
    """Terrain's queries run on hosc.model.terrain_kernels; the numpy form (Terrain._box_distances, each box's
    distance, closest point and normal, then the least) is the reference: over the boxes' faces, edges and
    corners, above, beside and inside them."""
    terrain = Terrain(TerrainConfig(kind=kind))
    rng = np.random.default_rng(7)
    points = np.column_stack([rng.uniform(-0.5, 2.5, 300), rng.uniform(-0.5, 0.5, 300), rng.uniform(-0.15, 0.25, 300)])
    # Points exactly on box corners and faces, where the nearest box and face are ties.
    corners = [b.centre + b.rotation @ (b.half * rng.choice([-1.0, 1.0], size=3)) for b in terrain.boxes[:20]]
    faces = [b.centre + b.rotation @ (b.half * np.array([0.3, -0.2, 1.0])) for b in terrain.boxes[:20]]
    points = np.vstack([points, corners, faces])
    normals = terrain.normals_at(points)
    for point, normal in zip(points, normals, strict=True):
        distance, closest, reference_normals = terrain._box_distances(point)
        b = int(np.argmin(distance))
        got_closest, got_normal = terrain.closest_point(point)
        np.testing.assert_allclose(got_closest, closest[b], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got_normal, reference_normals[b], rtol=0, atol=1e-12)
        np.testing.assert_allclose(normal, reference_normals[b], rtol=0, atol=1e-12)
        assert terrain.signed_distance(point) == pytest.approx(distance[b], abs=1e-12)
    # A point that is not finite has no nearest box, and a foot off the boxes has nowhere to rest.
    nan = np.array([np.nan, 0.0, 0.1])
    assert np.isnan(terrain.signed_distance(nan)) and np.isnan(terrain.closest_point(nan)).all()
    assert np.isnan(terrain.normals_at(nan)).all()
    for x, y in ((np.nan, 0.0), (100.0, 0.0)):
        with pytest.raises(ValueError, match=r"is off the terrain"):
            terrain.sphere_resting_point(x, y, 0.015)


@pytest.mark.parametrize("kind", ["slope", "steps", "rough"])
def test_the_compiled_faces_are_the_numpy_reference(kind):
    terrain = Terrain(TerrainConfig(kind=kind))
    rng = np.random.default_rng(8)
    # Over the course, far off it (-1), and on the boxes' vertical edges.
    points = np.column_stack([rng.uniform(-1.0, 3.0, 2000), rng.uniform(-0.8, 0.8, 2000)])
    edges = np.array([(b.centre + b.rotation @ (b.half * [1.0, -1.0, 1.0]))[:2] for b in terrain.boxes])
    points = np.vstack([points, edges, [[100.0, 0.0], [0.0, -100.0]]])
    faces = terrain.faces_at(points)
    np.testing.assert_array_equal(faces, terrain._faces_reference(points))
    # A point that is not finite is on no face (and so never clear of the edges).
    assert terrain.faces_at([[np.nan, 0.0], [0.5, np.inf]]).tolist() == [-1, -1]
    assert not terrain.clear_of_edges(np.array([[np.nan, 0.0]]), 0.04).any()
    assert (faces == -1).any() and len(np.unique(faces)) > 3


def test_the_slope_and_the_steps_have_their_shapes():
    slope = Terrain(TerrainConfig(kind="slope", slope_deg=15.0, start=0.6, ramp_length=0.5, top_length=0.5))
    rise = 0.5 * np.tan(np.radians(15.0))
    for x, z in ((0.5, 0.0), (0.85, 0.25 * np.tan(np.radians(15.0))), (1.3, rise), (1.85, rise / 2), (2.2, 0.0)):
        assert slope.height(x, 0.1) == pytest.approx(z, abs=1e-12)
    np.testing.assert_allclose(slope.normal(0.85, 0.0), [-np.sin(np.radians(15.0)), 0, np.cos(np.radians(15.0))])
    np.testing.assert_allclose(slope.normal(1.85, 0.0), [np.sin(np.radians(15.0)), 0, np.cos(np.radians(15.0))])
    steps = Terrain(TerrainConfig(kind="steps", step_rise=0.06, step_tread=0.3, step_count=2, top_length=0.5))
    heights = [steps.height(x, 0.0) for x in (0.5, 0.7, 1.0, 1.3, 1.55, 1.8)]
    np.testing.assert_allclose(heights, [0.0, 0.06, 0.12, 0.12, 0.06, 0.0], atol=1e-12)


def test_the_rough_field_keeps_its_bounds_and_its_seed():
    config = TerrainConfig(kind="rough", rough_height=0.04, rough_tilt_deg=15.0, rough_seed=7)
    rough = Terrain(config)
    xs = np.linspace(config.start + 0.01, config.start + config.rough_length - 0.01, 40)
    ys = np.linspace(-0.5, 0.5, 21)
    heights = np.array([[rough.height(x, y) for y in ys] for x in xs])
    # A box's top corner is at most half its diagonal times sin(tilt) above or below its centre.
    corner = rough.boxes[-1].half[0] * np.sqrt(2) * np.sin(np.radians(15.0))
    assert np.abs(heights).max() <= 0.04 + corner
    assert heights.std() > 0.01
    # At each cell's centre the surface is its box's top: at most rough_height high, tilted at most rough_tilt_deg.
    cells = rough.boxes[3:]
    assert len(cells) == round(config.rough_length / config.rough_cell) * round(config.rough_width / config.rough_cell)
    for box in cells:
        top = box.centre + box.half[2] * box.rotation[:, 2]
        assert abs(top[2]) <= 0.04
        assert rough.height(*top[:2]) == pytest.approx(top[2], abs=1e-12)
        assert np.degrees(np.arccos(rough.normal(*top[:2])[2])) <= 15.0 + 1e-9
    again = Terrain(config)
    assert [b.centre.tolist() for b in again.boxes] == [b.centre.tolist() for b in rough.boxes]
    other = Terrain(TerrainConfig(kind="rough", rough_seed=8))
    assert other.height(1.0, 0.0) != rough.height(1.0, 0.0)


def test_a_slope_steeper_than_the_friction_holds_is_refused():
    with pytest.raises(
        ValueError, match=r"terrain\.slope_deg=25\.0 needs friction above tan\(slope\) = 0\.466; terrain\.friction=0\.4"
    ):
        TerrainConfig(kind="slope", slope_deg=25.0, friction=0.4).validate()
    with pytest.raises(
        ValueError, match=r"terrain\.step_rise=0\.2 is out of range; allowed: 0\.0 <= terrain\.step_rise <= 0\.12"
    ):
        TerrainConfig(kind="steps", step_rise=0.2).validate()


@pytest.mark.slow
@pytest.mark.parametrize("normals", ["terrain", "flat"])
def test_rough_stand_stands_on_tilted_boxes_without_slipping(normals):
    """RoughStand: each foot on a face of a box tilted up to 15 degrees, the robot stands for 3 s on the true normals
    and on the flat-ground assumption, with no foot slipping."""
    from pydrake.systems.analysis import Simulator

    from hosc.diagrams.simulation import MakeSimulation
    from hosc.scenario import load_scenario

    scenario = load_scenario(scenario_name="RoughStand", scenario_text=f"{{controller: {{normals: {normals}}}}}")
    terrain = Terrain(scenario.terrain)
    offsets = np.array([(0.25 * sx, 0.185 * sy) for sx in (1, -1) for sy in (1, -1)])
    feet = offsets + scenario.initial_state.base_xy
    # The scenario's feet stand on faces, 2 cm clear of the boxes' edges, on faces of different tilts.
    assert terrain.clear_of_edges(feet, 0.02).all()
    tilts = [np.arccos(terrain.sphere_resting_point(x, y, 0.015)[2][2]) for x, y in feet]
    assert max(tilts) - min(tilts) > np.radians(3.0)
    simulation = MakeSimulation(scenario)
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(scenario.simulation_duration)
    metrics = simulation.Metrics(simulator.get_context())
    assert not metrics["fell"]
    # Stiction: the feet stay within a millimetre (a foot's radius is 15 mm).
    assert metrics["foot_slip_max_m"] < 1e-3
    if normals == "flat":
        # Vertical forces on a face tilted by theta have the tangential-to-normal ratio tan(theta): the flat-ground
        # assumption needs the friction of the steepest face under a foot, within the 5 % its small tangential
        # forces for the base's regulation add or take.
        assert metrics["required_mu_max"] == pytest.approx(np.tan(max(tilts)), rel=0.05)
