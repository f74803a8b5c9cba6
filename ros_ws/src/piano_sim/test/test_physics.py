"""Key activation, fingertip presses, the pedal and forearm contacts in the real simulation."""

import math

import numpy as np
import pytest

from piano_sim.errors import ConfigError
from piano_sim.physics import PhysicsSnapshot, PianoPhysics
from piano_sim.piano import KEY_POSITIONS

WHITE_MAX_ANGLE = math.atan(0.01 / 0.15)
HALF_DEGREE = math.radians(0.5)


def key_qpos_address(physics, key, colour):
    model = physics.model
    return model.jnt_qposadr[model.joint(f"piano/{colour}_key_{key}_joint").id]


@pytest.mark.parametrize(
    "short_of_full, active", [(0.9 * HALF_DEGREE, True), (1.1 * HALF_DEGREE, False)]
)
def test_activation_is_within_half_a_degree_of_full_travel(physics, short_of_full, active):
    joint_positions = physics.joint_positions.copy()
    key_state = np.zeros(88)
    key_state[39] = (WHITE_MAX_ANGLE - short_of_full) / WHITE_MAX_ANGLE
    physics.set_state(joint_positions, key_state)
    assert physics.key_activation[39] == active
    assert physics.key_activation.sum() == int(active)
    address = key_qpos_address(physics, 39, "white")
    np.testing.assert_allclose(physics.data.qpos[address], WHITE_MAX_ANGLE - short_of_full)


def test_pushed_key_goes_down_and_springs_back(physics, neutral_command):
    body = physics.model.body("piano/white_key_39").id
    command = neutral_command(physics)
    physics.data.xfrc_applied[body, 2] = -10.0  # N, downwards on the key's centre
    for _ in range(5):
        physics.step(command)
    assert np.flatnonzero(physics.key_activation).tolist() == [39]
    np.testing.assert_allclose(physics.key_state[39], 1.0, atol=0.02)
    physics.data.xfrc_applied[body] = 0.0
    for _ in range(10):
        physics.step(command)
    assert not physics.key_activation.any()
    assert physics.key_state[39] < 0.01  # back against the upper stop


def _press_with_index_finger(physics, neutral_command, key):
    """Shifts the right hand so its index tip is over ``key``, then curls the finger onto it."""
    names = physics.actuator_names
    tx = names.index("rh_forearm_tx")
    tx_joint = physics.joint_names.index("rh_forearm_tx")
    relaxed = neutral_command(physics)
    curled = relaxed.copy()
    curled[names.index("rh_A_FFJ3")] = 1.5708
    curled[names.index("rh_A_WRJ1")] = 0.2
    # The curled tip's offset along the keyboard from the forearm slide, measured over key 52.
    physics.reset()
    for command in [relaxed] * 15 + [curled] * 20:
        physics.step(command)
    offset = physics.fingertip_positions[1, 1] - physics.joint_positions[tx_joint]
    physics.reset()
    relaxed[tx] = curled[tx] = KEY_POSITIONS[key, 1] - offset
    for command in [relaxed] * 15 + [curled] * 20:
        physics.step(command)
    return relaxed


@pytest.mark.parametrize("key", [51, 54, 57, 60])  # white, black, black, white
def test_fingertip_pressing_a_key_activates_exactly_that_key(physics, neutral_command, key):
    relaxed = _press_with_index_finger(physics, neutral_command, key)
    assert np.flatnonzero(physics.key_activation).tolist() == [key]
    for _ in range(15):
        physics.step(relaxed)
    assert not physics.key_activation.any()


def test_sustain_is_the_last_command_value(physics, neutral_command):
    command = neutral_command(physics)
    for value, down in [(0.49, False), (0.5, True), (1.0, True), (0.0, False)]:
        command[-1] = value
        physics.step(command)
        assert physics.sustain_state == value
        assert physics.sustain_activation == down


def test_forearm_contact_is_detected(physics, neutral_command):
    command = neutral_command(physics)
    assert not physics.forearms_touch()
    # Both forearms slide towards y = 0 until they meet.
    command[physics.actuator_names.index("rh_forearm_tx")] = -0.15
    command[physics.actuator_names.index("lh_forearm_tx")] = 0.15
    touched = []
    for _ in range(20):
        physics.step(command)
        touched.append(physics.forearms_touch())
    assert not touched[0] and any(touched)


def test_reset_restores_the_initial_state_with_a_hand_offset(physics, neutral_command):
    forearms = [physics.model.body(f"{p}_shadow_hand/{p}_forearm").id for p in ("rh", "lh")]
    rest = physics.data.xpos[forearms].copy()
    for _ in range(3):
        physics.step(np.ones(len(physics.actuator_names)))
    physics.reset(hand_offset=0.03)
    assert physics.time == 0.0 and physics.sustain_state == 0.0
    np.testing.assert_allclose(physics.data.xpos[forearms] - rest, [[0, 0.03, 0]] * 2, atol=1e-12)
    np.testing.assert_allclose(physics.joint_positions, 0.0)


def test_a_restored_snapshot_replays_the_same_steps_bit_for_bit(physics, hand_dir):
    commands = np.random.default_rng(3).uniform(
        *physics.ctrl_range.T, (12, len(physics.ctrl_range))
    )
    physics.reset(hand_offset=0.02)
    for command in commands[:4]:
        physics.step(command)
    snapshot = physics.snapshot()

    def play(played):
        states = []
        for command in commands[4:]:
            played.step(command)
            states.append(np.concatenate([played.data.qpos, played.data.qvel, played.key_state]))
        return np.array(states), played.sustain_state

    first = play(physics)
    other = PianoPhysics(hand_dir=hand_dir)
    other.restore(snapshot)
    assert other.hand_offset == 0.02 and other.time == pytest.approx(4 * physics.control_timestep)
    replayed = play(other)
    physics.restore(snapshot)
    again = play(physics)
    for states, sustain in (replayed, again):
        np.testing.assert_array_equal(states, first[0])
        assert sustain == first[1]
    assert np.ptp(first[0], axis=0).max() > 0.01  # the hands did move


def test_a_snapshot_of_another_size_is_refused(physics):
    snapshot = physics.snapshot()
    truncated = PhysicsSnapshot(snapshot.integration_state[:-1], 0.0, 0.0)
    with pytest.raises(ConfigError, match="state values"):
        physics.restore(truncated)


def test_a_control_step_leaves_mjdata_up_to_date_with_the_new_state(physics):
    """RoboPianist's legacy step: after the substeps mj_step1 refreshes positions, velocities
    and contacts, so rewards read the state after the step, not 5 ms before it."""
    import mujoco

    rng = np.random.default_rng(2)
    low, high = physics.ctrl_range.T
    for _ in range(3):
        physics.step(rng.uniform(low, high))
    fresh = mujoco.MjData(physics.model)
    state = np.empty(mujoco.mj_stateSize(physics.model, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(physics.model, physics.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_setState(physics.model, fresh, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(physics.model, fresh)
    for field in ("actuator_velocity", "site_xpos", "geom_xpos"):
        np.testing.assert_array_equal(getattr(physics.data, field), getattr(fresh, field), field)
    assert physics.data.ncon == fresh.ncon
    # and the steps themselves are plain MuJoCo steps: the same states as mj_step alone
    twin = PianoPhysics(physics.config)
    plain = mujoco.MjData(twin.model)
    command = rng.uniform(low, high)
    twin.step(command)
    plain.ctrl[:] = command[:-1]
    mujoco.mj_step(twin.model, plain, nstep=twin.n_substeps)
    np.testing.assert_array_equal(twin.data.qpos, plain.qpos)
    np.testing.assert_array_equal(twin.data.qvel, plain.qvel)


def test_key_state_is_normalised_by_the_compiled_limits(physics):
    for key, colour in ((39, "white"), (40, "black")):
        joint = physics.model.joint(f"piano/{colour}_key_{key}_joint")
        assert physics.key_max_angle[key] == joint.range[1]
    rng = np.random.default_rng(4)
    key_state = rng.uniform(0, 1, 88)
    physics.set_state(physics.joint_positions.copy(), key_state)
    angles = physics.data.qpos[physics._key_qpos]
    np.testing.assert_array_equal(physics.key_state, angles / physics.key_max_angle)
