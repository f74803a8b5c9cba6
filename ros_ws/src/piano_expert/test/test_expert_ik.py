"""HandIK: fingertips to reachable targets, limits, the J1 + J2 tendons, pushing servos."""

import numpy as np
import pytest

from piano_expert.ik import NUM_TIPS, HandIK, IKConfig, IKError
from piano_sim.physics import PianoPhysics

MM = 1e-3


@pytest.fixture(scope="module")
def physics():
    return PianoPhysics()


@pytest.fixture(scope="module", params=[0, 1], ids=["right", "left"])
def ik(request, physics):
    return HandIK(
        physics.model, request.param, physics.joint_names, physics.actuator_names,
        IKConfig(iterations=100),
    )  # fmt: skip


def _reachable_pose(ik, rng):
    """A pose near the middle of the ranges, and a start a little away from it."""
    middle = (ik.lower + ik.upper) / 2
    pose = np.clip(middle + rng.uniform(-0.3, 0.3, middle.shape), ik.lower, ik.upper)
    start = np.clip(pose + rng.normal(0.0, 0.15, pose.shape), ik.lower, ik.upper)
    return pose, start


def test_ik_brings_each_fingertip_to_a_reachable_target_within_2mm(ik):
    rng = np.random.default_rng(0)
    for finger in range(NUM_TIPS):
        pose, start = _reachable_pose(ik, rng)
        target = ik.fingertips(pose)
        weights = np.zeros(NUM_TIPS)
        weights[finger] = 1.0
        solution = ik.solve(target, weights, start)
        error = np.linalg.norm(ik.fingertips(solution)[finger] - target[finger])
        assert error < 2 * MM, (finger, error)
        assert np.all(solution >= ik.lower) and np.all(solution <= ik.upper)


def test_ik_brings_all_five_fingertips_together_within_2mm(ik):
    rng = np.random.default_rng(1)
    pose, start = _reachable_pose(ik, rng)
    targets = ik.fingertips(pose)
    solution = ik.solve(targets, np.ones(NUM_TIPS), start)
    assert np.linalg.norm(ik.fingertips(solution) - targets, axis=1).max() < 2 * MM


def test_ik_stays_within_the_ranges_for_an_unreachable_target(ik):
    start = (ik.lower + ik.upper) / 2
    far = ik.fingertips(start) + np.array([0.0, 0.0, -1.0])  # a metre below the keys
    solution = ik.solve(far, np.ones(NUM_TIPS), start)
    assert np.all(solution >= ik.lower) and np.all(solution <= ik.upper)
    assert np.any(np.isclose(solution, ik.lower) | np.isclose(solution, ik.upper))


def test_a_target_box_is_reached_anywhere_inside_it(ik):
    start = (ik.lower + ik.upper) / 2
    tips = ik.fingertips(start)
    slack = np.full((NUM_TIPS, 3), 0.01)
    solution = ik.solve(tips + 0.005, np.ones(NUM_TIPS), start, slack=slack)
    assert np.array_equal(solution, start)  # already inside every box: nothing to do


def test_fixed_coordinates_keep_their_value(ik):
    rng = np.random.default_rng(2)
    pose, start = _reachable_pose(ik, rng)
    fixed = np.zeros(len(ik.actuator_names), bool)
    fixed[[ik.index_of(ik.side.prefix + "forearm_tx"), ik.index_of(ik.side.prefix + "WRJ1")]] = (
        True
    )
    solution = ik.solve(ik.fingertips(pose), np.ones(NUM_TIPS), start, fixed=fixed)
    assert np.array_equal(solution[fixed], start[fixed])


def test_a_tendon_actuator_is_the_sum_of_its_joints_split_evenly(physics, ik):
    names = list(physics.joint_names)
    positions = np.zeros(len(names))
    prefix = ik.side.prefix
    positions[names.index(prefix + "FFJ2")] = 0.5
    positions[names.index(prefix + "FFJ1")] = 0.3
    coordinates = ik.actuator_coordinates(positions)
    assert coordinates[ik.index_of(prefix + "A_FFJ0")] == pytest.approx(0.8)
    # posed from its coordinates, the finger bends both joints by half the tendon length
    split = positions.copy()
    split[names.index(prefix + "FFJ2")] = split[names.index(prefix + "FFJ1")] = 0.4
    assert np.allclose(ik.points(coordinates), ik.measured_points(split))


def test_force_offsets_use_only_the_pushing_fingers_own_joints(ik):
    pose = (ik.lower + ik.upper) / 2
    forces = np.zeros((NUM_TIPS, 3))
    forces[1, 2] = -2.0  # the index finger pushes down
    offsets = ik.force_offsets(pose, forces)
    moved = {name.split("_A_")[-1] for name, o in zip(ik.actuator_names, offsets) if o != 0}
    assert moved and moved <= {"FFJ4", "FFJ3", "FFJ0"}


def test_bad_shapes_are_refused(physics, ik):
    start = (ik.lower + ik.upper) / 2
    with pytest.raises(IKError, match="targets"):
        ik.solve(np.zeros((4, 3)), np.ones(4), start)
    with pytest.raises(IKError, match="initial"):
        ik.solve(np.zeros((5, 3)), np.ones(5), start[:-1])
    with pytest.raises(IKError, match="joint positions"):
        ik.actuator_coordinates(np.zeros(3))
    with pytest.raises(IKError, match="hand_index"):
        HandIK(physics.model, 2, physics.joint_names, physics.actuator_names)
