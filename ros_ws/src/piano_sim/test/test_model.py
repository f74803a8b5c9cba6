"""The compiled model matches RoboPianist's numbers (FACTS_ROBOPIANIST.md sections 1 and 2)."""

import mujoco
import numpy as np
import pytest

from piano_sim.physics import PianoPhysics
from piano_sim.scene import SceneConfig

# atan(0.01 / 0.15). FACTS_ROBOPIANIST.md prints 0.0666682, a typo: its own activation margin
# (0.5 deg = 0.1311 of white travel) and RoboPianist's formula both give 0.0665682.
WHITE_MAX_ANGLE = 0.0665682
BLACK_MAX_ANGLE = 0.0886559
BLACK_PITCH_CLASSES_FROM_A = {1, 4, 6, 9, 11}

HAND_JOINTS = [
    "WRJ2", "WRJ1", "FFJ4", "FFJ3", "FFJ2", "FFJ1", "MFJ4", "MFJ3", "MFJ2", "MFJ1",
    "RFJ4", "RFJ3", "RFJ2", "RFJ1", "LFJ5", "LFJ4", "LFJ3", "LFJ2", "LFJ1",
    "THJ5", "THJ4", "THJ3", "THJ2", "THJ1", "forearm_tx", "forearm_ty",
]  # fmt: skip
FINGER_ACTUATORS = {  # name: (kp, ctrlrange)
    "A_WRJ2": (10, (-0.523599, 0.174533)),
    "A_WRJ1": (8, (-0.698132, 0.488692)),
    "A_THJ5": (0.4, (-1.0472, 1.0472)),
    "A_THJ4": (1, (0, 1.22173)),
    "A_THJ3": (0.5, (-0.20944, 0.20944)),
    "A_THJ2": (1.5, (-0.698132, 0.698132)),
    "A_THJ1": (1, (-0.261799, 1.5708)),
    **{f"A_{f}J4": (1, (-0.349066, 0.349066)) for f in ("FF", "MF", "RF", "LF")},
    **{f"A_{f}J3": (1, (-0.261799, 1.5708)) for f in ("FF", "MF", "RF", "LF")},
    **{f"A_{f}J0": (0.5, (0, 3.1415)) for f in ("FF", "MF", "RF", "LF")},
    "A_LFJ5": (1, (0, 0.785398)),
}
ACTUATOR_ORDER = [
    "A_WRJ2", "A_WRJ1", "A_THJ5", "A_THJ4", "A_THJ3", "A_THJ2", "A_THJ1",
    "A_FFJ4", "A_FFJ3", "A_FFJ0", "A_MFJ4", "A_MFJ3", "A_MFJ0", "A_RFJ4", "A_RFJ3", "A_RFJ0",
    "A_LFJ5", "A_LFJ4", "A_LFJ3", "A_LFJ0", "forearm_tx", "forearm_ty",
]  # fmt: skip
FOREARM_TX_RANGE = {"rh_": (-0.7605, 0.4605), "lh_": (-0.4605, 0.7605)}


def key_joint(model, key):
    colour = "black" if key % 12 in BLACK_PITCH_CLASSES_FROM_A else "white"
    return model.joint(f"piano/{colour}_key_{key}_joint")


def test_keys_have_robopianist_geometry_and_joints(physics):
    model = physics.model
    black = [k for k in range(88) if k % 12 in BLACK_PITCH_CLASSES_FROM_A]
    assert len(black) == 36
    for key in range(88):
        joint = key_joint(model, key)
        max_angle = BLACK_MAX_ANGLE if key in black else WHITE_MAX_ANGLE
        np.testing.assert_allclose(joint.range, [0, max_angle], atol=1e-7)
        assert model.jnt_type[joint.id] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(joint.axis, [0, 1, 0])
        np.testing.assert_allclose(joint.stiffness, 2.0)
        np.testing.assert_allclose(joint.qpos_spring, -0.0174533, atol=1e-7)
        np.testing.assert_allclose(joint.damping, 0.05)
        np.testing.assert_allclose(joint.armature, 0.001)
        geom = model.geom(model.body_geomadr[joint.bodyid[0]])
        half_length = 0.045 if key in black else 0.075
        np.testing.assert_allclose(joint.pos, [-half_length, 0, 0])  # hinge at the back
        np.testing.assert_allclose(
            model.body_mass[joint.bodyid[0]], 0.02 if key in black else 0.04
        )
        assert (geom.contype, geom.conaffinity) == (0, 1)
        np.testing.assert_allclose(geom.solref, [0.01, 1])
    # Key joints come in key order, so qpos follows MIDI pitch 21 + k.
    addresses = [model.jnt_qposadr[key_joint(model, k).id] for k in range(88)]
    assert addresses == sorted(addresses)


@pytest.mark.parametrize(
    "key, position",
    [
        (0, (0.0, -0.59925, 0.01125)),
        (1, (-0.03, -0.5875, 0.026)),
        (39, (0.0, -0.05875, 0.01125)),  # C4 = MIDI 60
        (40, (-0.03, -0.6105 + 24 * 0.0235, 0.026)),  # C#4, right of white key 23
        (87, (0.0, 0.59925, 0.01125)),
    ],
)
def test_key_positions(physics, key, position):
    body = key_joint(physics.model, key).bodyid[0]
    np.testing.assert_allclose(physics.data.xpos[body], position, atol=1e-9)


def test_actuators_names_and_ranges(physics):
    model = physics.model
    assert model.nu == 44 and len(physics.actuator_names) == 45
    assert physics.actuator_names[-1] == "sustain"
    np.testing.assert_allclose(physics.ctrl_range[-1], [0, 1])
    for hand_index, prefix in enumerate(("rh_", "lh_")):
        names = physics.actuator_names[22 * hand_index : 22 * (hand_index + 1)]
        assert list(names) == [prefix + name for name in ACTUATOR_ORDER]
        for index, name in enumerate(ACTUATOR_ORDER):
            actuator = 22 * hand_index + index
            if name == "forearm_tx":
                kp, ctrlrange = 300, FOREARM_TX_RANGE[prefix]
            elif name == "forearm_ty":
                kp, ctrlrange = 300, (0, 0.06)
            else:
                kp, ctrlrange = FINGER_ACTUATORS[name]
            np.testing.assert_allclose(model.actuator_gainprm[actuator, 0], kp)
            np.testing.assert_allclose(physics.ctrl_range[actuator], ctrlrange, atol=1e-9)
        np.testing.assert_allclose(model.actuator_forcerange[22 * hand_index], [-10, 10])


def test_joint_names_and_forearm_dofs(physics):
    model = physics.model
    expected = [p + name for p in ("rh_", "lh_") for name in HAND_JOINTS]
    assert list(physics.joint_names) == expected
    for prefix in ("rh_", "lh_"):
        tx = model.joint(f"{prefix[:2]}_shadow_hand/{prefix}forearm_tx")
        ty = model.joint(f"{prefix[:2]}_shadow_hand/{prefix}forearm_ty")
        np.testing.assert_allclose(tx.range, FOREARM_TX_RANGE[prefix], atol=1e-9)
        np.testing.assert_allclose(ty.range, [0, 0.06])
        # Critical damping 2 sqrt(M0 k) of RoboPianist's forearm: 67.476 for k = 300.
        for joint in (tx, ty):
            np.testing.assert_allclose(
                model.dof_damping[model.jnt_dofadr[joint.id]], 67.476, atol=1e-3
            )
    assert model.opt.timestep == 0.005 and model.opt.impratio == 10
    assert physics.n_substeps == 10


def test_hands_are_placed_like_robopianist(physics):
    tips = physics.fingertip_positions
    np.testing.assert_allclose(tips[0], [0.055, 0.047, 0.111], atol=6e-4)  # right thumb
    np.testing.assert_allclose(tips[4], [-0.0295, 0.183, 0.12], atol=6e-4)  # right little
    np.testing.assert_allclose(tips[5], [0.055, -0.047, 0.111], atol=6e-4)  # left thumb
    np.testing.assert_allclose(tips[9], [-0.0295, -0.183, 0.12], atol=6e-4)  # left little


def test_forearm_slides_move_along_keyboard_and_into_it(physics, neutral_command):
    forearm = physics.model.body("rh_shadow_hand/rh_forearm").id
    rest = physics.data.xpos[forearm].copy()
    command = neutral_command(physics)
    command[physics.actuator_names.index("rh_forearm_tx")] = 0.1
    command[physics.actuator_names.index("rh_forearm_ty")] = 0.05
    for _ in range(20):
        physics.step(command)
    np.testing.assert_allclose(physics.data.xpos[forearm] - rest, [-0.05, 0.1, 0], atol=2e-3)


def test_reduced_action_space(hand_dir):
    physics = PianoPhysics(SceneConfig(reduced_action_space=True), hand_dir=hand_dir)
    assert physics.model.nu == 38 and physics.joints_per_hand == 23
    for name in ("rh_THJ5", "rh_THJ1", "rh_LFJ5", "rh_A_THJ5", "rh_A_THJ1", "rh_A_LFJ5"):
        assert name not in physics.joint_names + physics.actuator_names
    thj2 = physics.actuator_names.index("rh_A_THJ2")
    np.testing.assert_allclose(physics.ctrl_range[thj2], [0, 0.698132])
    np.testing.assert_allclose(physics.model.joint("rh_shadow_hand/rh_THJ2").range, [0, 0.698132])


def test_gravity_compensation_and_hand_collision_options(hand_dir):
    plain = PianoPhysics(
        SceneConfig(gravity_compensation=False, disable_hand_collisions=True), hand_dir=hand_dir
    )
    hand_bodies = [
        b for b in range(plain.model.nbody) if "shadow_hand/" in plain.model.body(b).name
    ]
    assert not plain.model.body_gravcomp[hand_bodies].any()
    hand_geoms = np.isin(plain.model.geom_bodyid, hand_bodies)
    collidable = hand_geoms & (plain.model.geom_contype | plain.model.geom_conaffinity > 0)
    assert collidable.sum() > 20
    assert (plain.model.geom_conaffinity[collidable] == 0).all()
    assert (plain.model.geom_contype[collidable] == 1).all()


def test_primitive_fingertips_replace_the_distal_meshes(hand_dir, physics):
    meshes = PianoPhysics(SceneConfig(primitive_fingertip_collisions=False), hand_dir=hand_dir)
    for model, geom_type in ((physics.model, mujoco.mjtGeom.mjGEOM_CAPSULE),
                             (meshes.model, mujoco.mjtGeom.mjGEOM_MESH)):  # fmt: skip
        distal = model.body("rh_shadow_hand/rh_ffdistal").id
        collision = [
            g for g in range(model.ngeom)
            if model.geom_bodyid[g] == distal and model.geom_contype[g] > 0
        ]  # fmt: skip
        assert [model.geom_type[g] for g in collision] == [geom_type]


def test_piano_base_is_a_static_body(physics):
    model = physics.model
    base = model.body("piano/base")
    assert base.weldid[0] == 0 and model.body_jntnum[base.id] == 0  # welded to the world
    geom = model.geom("piano/base")
    assert geom.bodyid == base.id
    np.testing.assert_array_equal(model.body_pos[base.id], [-0.127, 0, 0.02])


def test_black_keys_sum_in_robopianist_order():
    from piano_sim.piano import KEY_POSITIONS, PIANO_LENGTH, WHITE_KEY_PITCH

    # C#4 (key 40): its twin group starts at white key 23 (C4), first of the pair
    assert KEY_POSITIONS[40, 1] == -PIANO_LENGTH * 0.5 + 1 * WHITE_KEY_PITCH + 23 * WHITE_KEY_PITCH
    # A#4 (key 49): third of the triplet starting at white key 26 (F4)
    assert KEY_POSITIONS[49, 1] == -PIANO_LENGTH * 0.5 + 3 * WHITE_KEY_PITCH + 26 * WHITE_KEY_PITCH
    assert KEY_POSITIONS[1, 1] == 0.0225 + 0.5 * (-PIANO_LENGTH + 0.001)


def test_activation_threshold_is_robopianists_literal():
    from piano_sim.piano import ACTIVATION_THRESHOLD

    assert ACTIVATION_THRESHOLD == 0.00872665
