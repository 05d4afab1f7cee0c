"""Object-relative action targets: the frame labels read from an episode's subtasks and commanded targets, the
round trip between world actions and targets in a frame, and the refusals of `--policy.action_frame=object`."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lerobot_policy_gfvla.action_frames import ARM_DIMS, Frames, ObjectMove, focus_labels

REST = np.array([0.25, -0.38, 0.25])


def _episode() -> tuple[np.ndarray, np.ndarray, list[ObjectMove]]:
    """Two objects; the right arm (arm 1) rests, picks object 0 (frames 3-5), moves it onto object 1 (frames 6-9),
    retreats (10-11) and rests again (12-15); the left arm (arm 0) rests throughout."""
    t = 16
    objects = np.zeros((t, 2, 3))
    objects[:, 0] = (0.1, -0.2, 0.025)
    objects[:, 1] = (0.0, 0.12, 0.025)
    actions = np.zeros((t, 14))
    actions[:, 0:3] = (-0.25, -0.38, 0.25)
    right = np.tile(REST, (t, 1))
    right[3:6] = objects[0, 0] + (0, 0, 0.1)
    right[6:10] = objects[0, 1] + (0, 0, 0.06)
    right[10:12] = objects[0, 1] + (0, 0, 0.2)
    actions[:, ARM_DIMS : ARM_DIMS + 3] = right
    return actions, objects, [ObjectMove(arm=1, obj=0, target=1, start=6, end=10)]


def test_labels_follow_pick_place_retreat_and_rest():
    actions, objects, moves = _episode()
    labels = focus_labels(actions, objects, moves)
    world = 2
    assert labels[:, 0].tolist() == [world] * 16  # the left arm never moves
    assert labels[:, 1].tolist() == [world] * 3 + [0] * 3 + [1] * 4 + [1] * 2 + [world] * 4


def test_a_move_to_a_free_spot_is_in_the_world_frame():
    actions, objects, moves = _episode()
    free = [ObjectMove(arm=1, obj=0, target=None, start=6, end=10)]
    labels = focus_labels(actions, objects, free)
    assert labels[3:6, 1].tolist() == [0] * 3 and set(labels[6:, 1].tolist()) == {2}


def test_between_two_moves_without_rest_the_next_pick_starts_when_nearer_the_next_object():
    t = 12
    objects = np.zeros((t, 2, 3))
    objects[:, 0] = (0.0, 0.0, 0.0)
    objects[:, 1] = (1.0, 0.0, 0.0)
    actions = np.zeros((t, 14))
    path = np.linspace(0.0, 1.0, t)
    actions[:, ARM_DIMS] = path  # the right arm sweeps from object 0 towards object 1, never resting
    actions[:, ARM_DIMS + 1] = 0.05  # every commanded position differs: no frame between the moves is at rest
    moves = [ObjectMove(1, 0, None, 0, 3), ObjectMove(1, 1, None, 10, 12)]
    labels = focus_labels(actions, objects, moves)[:, 1]
    gap = labels[3:10]
    assert gap[0] == 2 and gap[-1] == 1  # first the free-spot frame of the first move, then the next pick
    assert (np.diff((gap == 1).astype(int)) >= 0).all()  # one switch, never back


def test_world_actions_round_trip_through_any_frame_and_follow_the_object():
    torch.manual_seed(0)
    objects = torch.randn(3, 2, 6)
    mean, std = torch.randn(14) * 0.1, torch.rand(14) + 0.1
    frames = Frames.build(objects, mean, std)
    action = torch.randn(3, 5, 14) * 0.5
    frame = torch.randint(0, 3, (3, 5, 2))
    back = frames.to_world(frames.to_frame(action, frame), frame)
    assert torch.allclose(back, action, atol=1e-4)
    # a target held relative to object 0 moves with it: 3 cm in x moves both arms' x by 3 cm
    moved = objects.clone()
    moved[:, 0, 0] += 0.03
    rel = frames.to_frame(action, torch.zeros_like(frame))
    shifted = Frames.build(moved, mean, std).to_world(rel, torch.zeros_like(frame))
    dx = (shifted - action).reshape(3, 5, 2, ARM_DIMS)[..., 0] * (std.reshape(2, ARM_DIMS)[:, 0] + 1e-8)
    assert torch.allclose(dx, torch.full_like(dx, 0.03), atol=1e-5)
    # the world frame is the normalized action itself
    world = torch.full_like(frame, 2)
    assert torch.allclose(frames.to_frame(action, world), action, atol=1e-5)


def test_object_frames_refuse_a_dataset_without_environment_state():
    from lerobot.configs import FeatureType, PolicyFeature

    from lerobot_policy_gfvla.configuration_gfvla import GfvlaConfig
    from lerobot_policy_gfvla.errors import GfvlaPolicyError

    cfg = GfvlaConfig(action_frame="object", use_graph=False)
    cfg.input_features = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(14,))}
    cfg.output_features = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(14,))}
    with pytest.raises(GfvlaPolicyError, match="needs observation.environment_state"):
        cfg.validate_features()
    with pytest.raises(GfvlaPolicyError, match="action_frame='sideways'"):
        GfvlaConfig(action_frame="sideways")
