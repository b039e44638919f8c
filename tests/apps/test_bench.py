"""hosc-bench: what it times exists, and a short run writes every stage."""

import json

import pytest

from hosc.apps import bench


def test_every_profiled_callback_of_the_breakdown_exists():
    for label, (cls, names) in bench.ProfiledCallbacks().items():
        for name in names:
            assert callable(getattr(cls, name, None)), f"{label}: {cls.__name__}.{name} does not exist"


@pytest.mark.slow
def test_a_short_bench_run_writes_every_stage(tmp_path):
    out = tmp_path / "bench.json"
    assert bench.main(["--samples", "10", "--json", str(out)]) == 0
    results = json.loads(out.read_text())
    for stage in ("tick", "tick_walk", "tick_hqp", "tick_walk_hqp"):
        assert results[stage]["n"] > 0 and results[stage]["median_us"] > 0.0
    shares = results["simulated_second_breakdown"]["shares"]
    assert 0.0 < shares["planner"] < 1.0 and 0.0 < shares["controller"] < 1.0
