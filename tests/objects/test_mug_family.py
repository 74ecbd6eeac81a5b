"""The mug family: the default is today's cup byte for byte, every mug of the splits is a valid,
graspable shape the expert's grasp lifts, and the splits are fixed, full and disjoint."""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

from ms_rcgrasp.hold import HoldTest
from ms_rcgrasp.objects import mug_family
from ms_rcgrasp.objects.mug_family import (FAMILY_SIZES, RANGES, MugParameters, candidates, collision_hulls, family,
                                           grasp_frame, handle_parts, lift_measurements, sample, split_of,
                                           visual_parts, write_mug)
from ms_rcgrasp.paths import CUP_DIR
from ms_rcgrasp.rl.evaluation import evaluate_expert

FAMILY = {split: family(split) for split in FAMILY_SIZES}


def test_the_default_mug_is_todays_cup_byte_for_byte(tmp_path):
    write_mug(MugParameters(), tmp_path)
    for name in ("cup.json", "cup_collision.obj", "cup_visual.obj", "handle.obj"):
        assert (tmp_path / name).read_bytes() == (CUP_DIR / name).read_bytes(), name


def test_the_splits_are_full_disjoint_and_the_same_every_time():
    names = {split: [p.name for p in mugs] for split, mugs in FAMILY.items()}
    assert {split: len(n) for split, n in names.items()} == FAMILY_SIZES
    assert not set(names["train"]) & set(names["test"]) and len(set(names["train"])) == FAMILY_SIZES["train"]
    assert names["test"] == [p.name for p in family("test")], "regenerated, the family is the same"
    assert all(split_of(p) == split for split, mugs in FAMILY.items() for p in mugs)
    assert MugParameters().name == "default" and MugParameters() not in FAMILY["test"]


@pytest.mark.parametrize("split", sorted(FAMILY_SIZES))
def test_every_mug_is_a_valid_graspable_shape(split):
    for params in FAMILY[split]:
        assert params.problems() == [], params.name
        assert all(part.is_watertight for part in visual_parts(params)), f"{params.name}: a visual part is open"
        bounds = trimesh.util.concatenate(visual_parts(params)).bounds
        for hull in collision_hulls(params):
            assert hull.is_convex and np.all(hull.bounds[0] >= bounds[0] - 1e-6) and np.all(hull.bounds[1] <= bounds[1] + 1e-6)
        grasp = grasp_frame(params)
        point, approach, closing = (np.asarray(grasp[k]) for k in ("point", "approach_direction", "closing_axis"))
        bar = Delaunay(handle_parts(params)[0].vertices)
        assert bar.find_simplex(point) >= 0, f"{params.name}: the grasp point is not inside the handle's bar"
        radial = point[:2] / np.linalg.norm(point[:2])
        assert np.dot(approach[:2], radial) < 0 and approach[2] < 0, "the hand points at the mug, from above"
        assert abs(np.dot(approach, closing)) < 1e-9 and abs(np.linalg.norm(closing) - 1) < 1e-9


def test_the_family_keeps_only_candidates_the_expert_lifted_on_every_measured_seed():
    measured = lift_measurements()
    members = {p.name for mugs in FAMILY.values() for p in mugs}
    assert all(measured[name]["held"] == measured[name]["episodes"] >= 3 for name in members)
    dropped = [name for name, m in measured.items() if m["held"] < m["episodes"]]
    assert dropped and not set(dropped) & members, "the measurement refused some candidates, none in the family"


def test_a_candidate_never_measured_is_named_with_the_script_to_run(monkeypatch):
    monkeypatch.setattr(mug_family, "lift_measurements", lambda: {})
    with pytest.raises(ValueError, match=r"mug-[0-9a-f]{8} has no lift measurement .*measure_mug_lifts.py"):
        family("test")


@pytest.mark.slow
@pytest.mark.parametrize("split", sorted(FAMILY_SIZES))
def test_the_experts_grasp_lifts_every_mug_of_the_split(split, tmp_path):
    """The measurement behind the family, repeated on one seed a mug: grasped, and carried in the lift."""
    for params in FAMILY[split]:
        write_mug(params, tmp_path / params.name)
        result = evaluate_expert(1, env_kwargs={"cup": str(tmp_path / params.name), "target_frame": "grasp"},
                                 hold=HoldTest())
        assert result["success_rate"] == 1.0 and result["held"] == 1, f"{params.name}: {result['outcomes']}"


def _measurement_script():
    path = Path(__file__).resolve().parents[2] / "scripts" / "measure_mug_lifts.py"
    spec = importlib.util.spec_from_file_location("measure_mug_lifts", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_measurement_script_finds_a_member_carried_and_a_refused_candidate_dropped():
    script, stream = _measurement_script(), candidates()
    refused = next(p for p in stream if lift_measurements()[p.name]["held"] == 0)
    assert script.measure(FAMILY["test"][0], 1) == {"episodes": 1, "grasped": 1, "held": 1}
    assert script.measure(refused, 1) == {"episodes": 1, "grasped": 1, "held": 0}, refused.name


def test_the_candidates_are_the_streams_valid_draws_in_order():
    rng, stream = np.random.default_rng(mug_family.FAMILY_SEED), candidates()
    valid = [p for p in (sample(rng) for _ in range(40)) if not p.problems()]
    assert [next(stream) for _ in valid] == valid


def test_draws_stay_within_the_ranges():
    rng = np.random.default_rng(0)
    for params in (sample(rng) for _ in range(200)):
        for name, (lo, hi) in RANGES.items():
            assert lo - 1e-9 <= getattr(params, name) <= hi + 1e-9, name


@pytest.mark.parametrize("changes, message", [
    (dict(handle_offset=0.019, handle_radius=0.008), "narrower than a finger"),
    (dict(outer_radius=0.09), "outer_radius 0.0900 outside"),
    (dict(grasp_height=0.074), "the grasp point must lie on the bar"),
    (dict(static_friction=0.6, dynamic_friction=0.7), "dynamic friction above static"),
])
def test_a_mug_the_tasks_cannot_grasp_is_named_and_not_written(tmp_path, changes, message):
    params = replace(MugParameters(), **changes)
    assert any(message in problem for problem in params.problems()), params.problems()
    with pytest.raises(ValueError, match="not a graspable mug"):
        write_mug(params, tmp_path / "bad")
    assert not (tmp_path / "bad").exists()
