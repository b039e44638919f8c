"""Writes tests/data/tick_states_<scenario>.npz: controller ticks recorded from walks, for the fast tests that hold
the compiled tick to the reference on them (tests/control/test_recorded_ticks.py).

Each file holds what the controller read at a selection of its ticks (TickInputs) and the memory it had then
(TickMemory's vector), nothing it computed: the tests compute both implementations' outputs themselves. The
selection covers every leg in swing, Eq. (33)'s load transitions, swing feet touching the ground (the
compensation's "at rest" rule), feet that touched down early and support through the rest of their swing, the
force allocator's QP where (29)'s closed form misses a torque limit or a least normal force (the guard), and
stances on the terrain's non-vertical normals, and spreads the rest over the run.

    .venv/bin/python tools/record_tick_states.py            # FlatWalk, StemWalk, RoughWalk
    .venv/bin/python tools/record_tick_states.py --scenario_name StemWalk
"""

import argparse
import pathlib

import numpy as np
from pydrake.systems.analysis import Simulator

from hosc import LimitBlasThreads
from hosc.control.hybrid_osc import TickMemory
from hosc.diagrams.simulation import MakeSimulation
from hosc.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
# How long each walk is recorded [s]: two gait cycles, and RoughWalk into its field of boxes (from 0.6 m ahead).
DURATIONS = {"FlatWalk": 9.0, "StemWalk": 9.0, "RoughWalk": 22.0}
# Ticks kept per category and in all.
PER_CATEGORY = 24
TOTAL = 200
FIELDS = (
    "q",
    "v",
    "planned_support",
    "base_references",
    "swing_foot_references",
    "load_transition",
    "tau_measured",
)


def _record(scenario_name: str, duration: float):
    """Every tick of a run: (inputs, memory vector, next memory vector)."""
    # With controller.early_touchdown, so that the states include feet held after an early touchdown, and
    # controller.lost_feet, so that their memory holds the support feet's anchors (no foot is lost in these walks:
    # tests/control/test_controller_tick.py loses one).
    text = f"{{simulation_duration: {duration}, controller: {{early_touchdown: true, lost_feet: true}}}}"
    scenario = load_scenario(scenario_name=scenario_name, scenario_text=text)
    simulation = MakeSimulation(scenario)
    tick = simulation.controller.tick
    original = tick.StepVectors
    recorded = []

    def recording(inputs, memory):
        outputs, next_memory = original(inputs, memory)
        recorded.append((inputs, np.array(memory), np.array(next_memory)))
        return outputs, next_memory

    tick.StepVectors = recording
    simulator = Simulator(simulation.diagram)
    simulation.SetInitialState(simulator.get_mutable_context())
    simulator.AdvanceTo(duration)
    return tick, recorded


def _categories(tick, recorded) -> dict[str, list[int]]:
    memory_fields = {"torque_limited": "allocator_torque_limited", "normal_limited": "allocator_normal_limited"}
    categories = {f"swing_{leg}": [] for leg in ("LF", "RF", "LH", "RH")}
    categories.update(
        transition=[], swing_foot_on_ground=[], landed_early=[], tilted_normals=[], torque_limited=[], normal_limited=[]
    )
    for k, (inputs, memory, next_memory) in enumerate(recorded):
        swing = inputs.planned_support < 0.5
        for i, leg in enumerate(("LF", "RF", "LH", "RH")):
            if swing[i]:
                categories[f"swing_{leg}"].append(k)
        if np.any(inputs.load_transition[6:8] >= 0):
            categories["transition"].append(k)
        if inputs.foot_contact is not None and np.any(swing & (inputs.foot_contact > 0.5)):
            categories["swing_foot_on_ground"].append(k)
        before, after = TickMemory.from_vector(memory), TickMemory.from_vector(next_memory)
        if after.early_touchdowns > before.early_touchdowns or np.any(before.landed_early & swing):
            categories["landed_early"].append(k)
        for category, field in memory_fields.items():
            if getattr(after, field) > getattr(before, field):
                categories[category].append(k)
        tick._model.SetState(inputs.q, inputs.v)
        normals = tick._terrain.normals_at(tick._model.CalcFootPositions()[~swing])
        if np.any(normals[:, 2] < np.cos(np.radians(2.0))):
            categories["tilted_normals"].append(k)
    return categories


def _spread(indices: list[int], count: int) -> list[int]:
    if len(indices) <= count:
        return list(indices)
    return [indices[int(round(j))] for j in np.linspace(0, len(indices) - 1, count)]


def Write(scenario_name: str, out_dir: pathlib.Path) -> pathlib.Path:
    tick, recorded = _record(scenario_name, DURATIONS[scenario_name])
    categories = _categories(tick, recorded)
    chosen = set()
    for indices in categories.values():
        chosen |= set(_spread(indices, PER_CATEGORY))
    rest = [k for k in range(len(recorded)) if k not in chosen]
    chosen |= set(_spread(rest, max(TOTAL - len(chosen), 0)))
    ticks = sorted(chosen)
    data = {name: np.array([getattr(recorded[k][0], name) for k in ticks], dtype=float) for name in FIELDS}
    contact = [recorded[k][0].foot_contact for k in ticks]
    data["foot_contact_read"] = np.array([c is not None for c in contact])
    data["foot_contact"] = np.array([np.ones(4) if c is None else c for c in contact], dtype=float)
    data["memory"] = np.array([recorded[k][1] for k in ticks])
    data["time"] = np.array([k * tick._config.period for k in ticks])
    data["scenario_name"] = np.array(scenario_name)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"tick_states_{scenario_name}.npz"
    np.savez_compressed(path, **data)
    counts = ", ".join(f"{name} {len(set(indices) & chosen)}" for name, indices in categories.items())
    print(f"{path}: {len(ticks)} of {len(recorded)} ticks ({counts})")
    return path


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario_name", choices=sorted(DURATIONS), action="append")
    parser.add_argument("--out_dir", type=pathlib.Path, default=ROOT / "tests" / "data")
    args = parser.parse_args()
    LimitBlasThreads()
    for name in args.scenario_name or list(DURATIONS):
        Write(name, args.out_dir)


if __name__ == "__main__":
    main()
