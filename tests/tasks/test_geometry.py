"""Grasp geometry and task conditions as pure functions (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_rcgrasp.tasks.geometry import (
    GraspThresholds,
    at_pregrasp,
    faces_grasp_direction,
    grasp_geometry,
    grasp_thresholds,
    updated_thresholds,
)

T = GraspThresholds()
GRASP = torch.tensor([[0.0, 0.0, 0.05]])
APPROACH = torch.tensor([[1.0, 0.0, 0.0]])
CLOSING = torch.tensor([[0.0, 1.0, 0.0]])


def geometry(tcp, hand_y=(0, 1, 0), hand_z=(1, 0, 0), opening=0.08):
    return grasp_geometry(torch.tensor([tcp], dtype=torch.float32), torch.tensor([hand_y], dtype=torch.float32),
                          torch.tensor([hand_z], dtype=torch.float32), GRASP, APPROACH, CLOSING,
                          torch.tensor([opening]), T)


def test_on_the_axis_in_front_of_the_handle():
    g = geometry((-0.1, 0.0, 0.05))
    assert g.along_axis.item() == pytest.approx(0.1)
    assert g.off_axis.item() == pytest.approx(0.0, abs=1e-7)
    assert g.pregrasp_distance.item() == pytest.approx(0.0, abs=1e-7)
    assert g.grasp_distance.item() == pytest.approx(0.1)
    assert faces_grasp_direction(g, T).item() and at_pregrasp(g, T).item()


def test_behind_the_grasp_point_is_not_the_pregrasp():
    g = geometry((0.02, 0.0, 0.05))
    assert g.along_axis.item() == pytest.approx(-0.02)
    assert g.pregrasp_distance.item() == pytest.approx(0.07)
    assert not at_pregrasp(g, T).item()


def test_roll_is_judged_modulo_the_grippers_half_turn():
    flipped = geometry((-0.1, 0, 0.05), hand_y=(0, -1, 0))
    assert flipped.roll_error.item() == pytest.approx(0.0, abs=1e-6)
    rolled = geometry((-0.1, 0, 0.05), hand_y=(0, np.cos(0.5), np.sin(0.5)))
    assert rolled.roll_error.item() == pytest.approx(0.5, abs=1e-5)
    assert not faces_grasp_direction(rolled, T).item()


def test_direction_error_is_the_angle_to_the_approach():
    g = geometry((-0.1, 0, 0.05), hand_z=(np.cos(0.3), np.sin(0.3), 0.0), hand_y=(-np.sin(0.3), np.cos(0.3), 0))
    assert g.direction_error.item() == pytest.approx(0.3, abs=1e-5)
    assert not faces_grasp_direction(g, T).item()


def test_thresholds_from_a_json_dict_and_typos_rejected():
    t = grasp_thresholds({"axis_distance": 0.03, "pregrasp_range": [0.04, 0.2]})
    assert t.axis_distance == 0.03 and t.pregrasp_range == (0.04, 0.2) and t.facing_angle == T.facing_angle
    assert grasp_thresholds(None) == T and grasp_thresholds(t) is t
    with pytest.raises(ValueError, match="axis_distanse"):
        grasp_thresholds({"axis_distanse": 0.03})


def test_thresholds_change_one_scalar_at_a_time_and_bad_changes_name_the_problem():
    tight = updated_thresholds(T, grasp_distance=0.006)
    assert tight.grasp_distance == 0.006 and tight.hold_distance == T.hold_distance and T.grasp_distance == 0.012
    with pytest.raises(KeyError, match="grasp_distanse"):
        updated_thresholds(T, grasp_distanse=0.006)
    with pytest.raises(KeyError, match="pregrasp_range"):
        updated_thresholds(T, pregrasp_range=0.1)  # a pair, not a scalar tolerance
    for bad in (float("nan"), float("inf"), 0.0, -0.01, True, "0.01"):
        with pytest.raises(ValueError, match="grasp_distance"):
            updated_thresholds(T, grasp_distance=bad)
