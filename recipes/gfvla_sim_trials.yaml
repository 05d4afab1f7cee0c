# Topic map for the simulated dual-arm world's trial bags (docs/raw_formats.md, "Dual-arm robot trial").
# Format and every key: conversion/gfvla_conversion/readers/topic_map.py. Read with gfvla_conversion.readers.trials.read_trial(bag, this file).
format: gfvla.topic_map/1
fps: 30
# The episode is the time all required streams overlap (held command streams do not cut its end).
span: common
# Largest allowed gap between neighbouring samples (s); a bigger gap is an error for cameras, state and action
# and masks the frames of an object pose.
max_gap_s: 0.1

cameras:
  top:
    topic: /camera/top/image_raw/compressed
    info: /camera/top/camera_info
    frame_id: camera_top
  oblique:
    topic: /camera/oblique/image_raw/compressed
    info: /camera/oblique/camera_info
    frame_id: camera_oblique

state:                       # measured: positions linear, orientations slerp, grippers linear
  poses:
    left: {topic: /left_arm/ee_pose, frame_id: world, position_unit: m}
    right: {topic: /right_arm/ee_pose, frame_id: world, position_unit: m}
  joints:
    - topic: /grippers/joint_states
      slots: {left_gripper: left_gripper, right_gripper: right_gripper}   # openness, 1 = open

action:                      # commanded at 5 Hz: the last command is held until the next one
  interpolation: hold
  max_gap_s: 0.5
  poses:
    left: {topic: /left_arm/target_pose, frame_id: world}
    right: {topic: /right_arm/target_pose, frame_id: world}
  joints:
    - topic: /grippers/command
      slots: {left_gripper: left_gripper, right_gripper: right_gripper}

instruction:
  topic: /instruction

entities:
  hands:                     # the end effectors play the hands
    - {id: left_gripper, arm: left, label: gripper}
    - {id: right_gripper, arm: right, label: gripper}
  # Blocks are found per bag from their topics; a block the cell loses for longer than max_gap_s is masked.
  discover_objects:
    topic: /objects/{id}/pose
    frame_id: world
    max_gap_s: 0.2
