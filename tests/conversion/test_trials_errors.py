"""Every user-causable failure of read_trial and load_topic_map is one GfvlaError line naming the file and the fix."""

import math
import shutil
from pathlib import Path

import pytest
import yaml
from conftest import one_line_error, shared_dir

import fixtures.bagmaker as bm
from fixtures.bagmaker import edit
from gfvla_conversion.common.errors import ConversionError, TopicMapError
from gfvla_conversion.readers.topic_map import load_topic_map, topic_map_from_dict
from gfvla_conversion.readers.trials import read_trial

RECIPE = Path(__file__).resolve().parents[2] / "recipes" / "gfvla_sim_trials.yaml"
REAL = shared_dir() / "fixtures" / "real"


def fails(call, *needles, kind=ConversionError) -> str:
    return one_line_error(kind, call, *needles)


def recipe(**changes) -> dict:
    data = yaml.safe_load(RECIPE.read_text())
    data.update(changes)
    return data


def trial(tmp_path, name="bad.mcap", mutate=None, **kw) -> Path:
    return bm.write_trial(tmp_path / name, mutate=mutate, **kw)


def test_shipped_recipe_loads():
    tm = load_topic_map(RECIPE)
    assert [c.name for c in tm.cameras] == ["top", "oblique"] and tm.fps == 30.0
    assert [h.id for h in tm.hands] == ["left_gripper", "right_gripper"]
    assert all(s.interpolation == "hold" for s in tm.action)


def test_truncated_mcap(tmp_path):
    good = trial(tmp_path, "good.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    fails(lambda: read_trial(cut, RECIPE), str(cut), "truncated", "mcap recover")


def test_not_an_mcap(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"SQLite format 3\0" + b"\0" * 100)
    fails(lambda: read_trial(junk, RECIPE), str(junk), "not an MCAP file")


@pytest.mark.parametrize(
    "name,has",
    [
        ("ros2_talker.mcap", "/topic (std_msgs/msg/String)"),
        ("ros2_cdr_test.mcap", "/test_topic (test_msgs/msg/BasicTypes)"),
    ],
)
def test_real_bags_hold_none_of_the_mapped_topics(name, has):
    if not (REAL / name).exists():
        pytest.skip("shared real fixtures are not on this machine")
    fails(
        lambda: read_trial(REAL / name, RECIPE),
        str(REAL / name),
        "holds none of the topics",
        has,
        "/left_arm/ee_pose",
        "/camera/top/image_raw/compressed",
    )


def test_missing_required_topic(tmp_path):
    bag = trial(tmp_path, mutate=lambda tp, k, t, m: None if tp == "/grippers/command" else (t, m))
    fails(lambda: read_trial(bag, RECIPE), str(bag), "lacks required topic(s) /grippers/command")


def test_unknown_message_type_for_a_mapped_topic(tmp_path):
    msgs = [(tp, ty, t, m) for tp, ty, t, m in bm.trial_messages() if tp != "/grippers/joint_states"]
    msgs += [
        ("/grippers/joint_states", "std_msgs/msg/String", bm.T0_NS + k * 10**7, {"data": "x"})
        for k in range(200)
    ]
    bag = bm.write_mcap(tmp_path / "type.mcap", sorted(msgs, key=lambda m: m[2]))
    fails(
        lambda: read_trial(bag, RECIPE),
        str(bag),
        "/grippers/joint_states is std_msgs/msg/String",
        "sensor_msgs/msg/JointState",
    )


def test_nan_pose(tmp_path):
    def nan(k, t, msg):
        if k == 50:
            msg["pose"]["position"]["x"] = math.nan
        return t, msg

    bag = trial(tmp_path, mutate=edit("/left_arm/ee_pose", nan))
    fails(lambda: read_trial(bag, RECIPE), str(bag), "/left_arm/ee_pose message 50", "NaN")


def test_non_monotonic_stamps(tmp_path):
    def back(k, t, msg):
        if k == 30:  # the header stamp goes back beyond the stamp tolerance, the log time does not
            h = t - 300_000_000
            msg["header"]["stamp"] = {"sec": h // 10**9, "nanosec": h % 10**9}
        return t, msg

    bag = trial(tmp_path, mutate=edit("/right_arm/ee_pose", back))
    fails(
        lambda: read_trial(bag, RECIPE),
        str(bag),
        "/right_arm/ee_pose",
        "message 30",
        "is not after message 29",
        "beyond the stamp tolerance",
        "--stamp-tolerance",
    )


def test_some_zero_header_stamps(tmp_path):
    def zero(k, t, msg):
        if k == 7:
            msg["header"]["stamp"] = {"sec": 0, "nanosec": 0}
        return t, msg

    bag = trial(tmp_path, mutate=edit("/grippers/joint_states", zero))
    fails(lambda: read_trial(bag, RECIPE), str(bag), "1 of", "header stamps are zero")


def test_gap_over_the_limit(tmp_path):
    bag = trial(tmp_path, mutate=edit("/right_arm/ee_pose", lambda k, t, m: None if 50 <= k < 80 else (t, m)))
    msg = fails(
        lambda: read_trial(bag, RECIPE),
        str(bag),
        "/right_arm/ee_pose has a gap over max_gap_s 0.1",
        "raise max_gap_s",
    )
    assert "frame" in msg and str(RECIPE) in msg


def test_gap_in_a_camera(tmp_path):
    bag = trial(
        tmp_path,
        mutate=edit("/camera/oblique/image_raw/compressed", lambda k, t, m: None if 20 <= k < 26 else (t, m)),
    )
    fails(lambda: read_trial(bag, RECIPE), "/camera/oblique/image_raw/compressed has a gap")


def test_episode_too_short_for_one_frame(tmp_path):
    bag = trial(tmp_path, duration=0.06)
    tm = topic_map_from_dict(recipe(span="/left_arm/ee_pose"), "short.yaml")
    fails(lambda: read_trial(bag, tm), str(bag), "too short for one frame")


def test_streams_that_do_not_overlap(tmp_path):
    bag = trial(tmp_path, duration=0.06)
    fails(lambda: read_trial(bag, RECIPE), str(bag), "do not overlap")


def test_wrong_frame_id(tmp_path):
    def frame(k, t, msg):
        msg["header"]["frame_id"] = "base_link"
        return t, msg

    bag = trial(tmp_path, mutate=edit("/left_arm/target_pose", frame))
    fails(lambda: read_trial(bag, RECIPE), str(bag), "'base_link'", "expects 'world'")


def test_undecodable_jpeg(tmp_path):
    def broken(k, t, msg):
        if k == 10:
            msg["data"] = b"\xff\xd8 not a jpeg"
        return t, msg

    bag = trial(tmp_path, mutate=edit("/camera/top/image_raw/compressed", broken))
    ep = read_trial(bag, RECIPE)  # images decode lazily: the writer meets the error frame by frame
    fails(lambda: list(ep.cameras["top"]), str(bag), "message 10", "cannot be decoded")


def test_bad_trial_metadata(tmp_path):
    bag = trial(tmp_path, metadata={**bm.TRIAL_METADATA, "events": "[{oops"})
    fails(lambda: read_trial(bag, RECIPE), str(bag), "gfvla_trial events is not valid JSON")


def test_rosbag2_folder_errors(tmp_path):
    folder = bm.write_rosbag2(tmp_path / "bag", parts=2)
    (folder / "part_2.mcap").unlink()
    fails(lambda: read_trial(folder, RECIPE), str(folder), "part_2.mcap", "ros2 bag reindex")
    (folder / "metadata.yaml").unlink()
    fails(
        lambda: read_trial(folder, RECIPE),
        str(folder),
        "without metadata.yaml",
        "part_1.mcap",
        "ros2 bag reindex",
    )
    sqlite = tmp_path / "sqlite_bag"
    sqlite.mkdir()
    (sqlite / "metadata.yaml").write_text(
        yaml.safe_dump(
            {
                "rosbag2_bagfile_information": {
                    "storage_identifier": "sqlite3",
                    "relative_file_paths": ["x.db3"],
                }
            }
        )
    )
    fails(lambda: read_trial(sqlite, RECIPE), "sqlite3", "ros2 bag convert")
    fails(lambda: read_trial(tmp_path / "nothing", RECIPE), "no such file or folder")


def test_truncated_file_inside_a_rosbag2_folder(tmp_path):
    folder = bm.write_rosbag2(tmp_path / "bag", parts=2)
    part = folder / "part_1.mcap"
    part.write_bytes(part.read_bytes()[:-200])
    fails(lambda: read_trial(folder, RECIPE), str(part), "truncated")


@pytest.mark.parametrize(
    "change,needles",
    [
        ({"fps": -1}, ["fps must be a positive number"]),
        ({"colour": 1}, ["unknown key(s) ['colour']"]),
        ({"format": "gfvla.topic_map/9"}, ["gfvla.topic_map/1"]),
        ({"span": "/nope"}, ["span '/nope'"]),
        ({"state": {"poses": {"left": {"topic": "/l"}}}}, ["state: slot(s) [", "'right_x'", "not mapped"]),
        ({"state": {"poses": {"left": {"topic": "/l", "position_unit": "cm"}}}}, ["position_unit 'cm'"]),
        (
            {
                "action": {
                    "poses": {"left": {"topic": "/a"}, "right": {"topic": "/b"}},
                    "joints": [
                        {"topic": "/g", "slots": {"left_gripper": "l", "right_gripper": "r"}},
                        {"topic": "/h", "slots": {"right_gripper": "r"}},
                    ],
                }
            },
            ["fed by more than one stream"],
        ),
        (
            {
                "action": {
                    "poses": {"left": {"topic": "/a"}, "right": {"topic": "/b"}},
                    "joints": [{"topic": "/g", "slots": {"left_grip": "l"}}],
                }
            },
            ["'left_grip' is not a 14-D slot"],
        ),
        ({"cameras": {"top cam": {"topic": "/c"}}}, ["camera name 'top cam'"]),
        (
            {"entities": {"hands": [{"id": "g", "arm": "left"}, {"id": "h", "arm": "left"}]}},
            ["one hand per arm"],
        ),
        ({"entities": {"discover_objects": {"topic": "/objects/pose"}}}, ["{id} placeholder"]),
    ],
)
def test_topic_map_errors(change, needles):
    fails(
        lambda: topic_map_from_dict(recipe(**change), "my_recipe.yaml"),
        "my_recipe.yaml",
        *needles,
        kind=TopicMapError,
    )


def test_topic_map_file_errors(tmp_path):
    fails(
        lambda: load_topic_map(tmp_path / "none.yaml"), "none.yaml", "no such topic map", kind=TopicMapError
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("fps: [30\ncameras: {}\n")
    fails(lambda: load_topic_map(bad), str(bad), "not valid YAML at line", kind=TopicMapError)
    shutil.copy(RECIPE, tmp_path / "ok.yaml")
    assert load_topic_map(tmp_path / "ok.yaml").source == str(tmp_path / "ok.yaml")


def test_fps_must_be_whole():
    fails(
        lambda: topic_map_from_dict(recipe(fps=29.97), "r.yaml"), "r.yaml", "whole number", kind=TopicMapError
    )


def test_millimetres_read_as_metres(tmp_path):
    def mm(k, t, msg):
        msg["pose"]["position"] = {a: 1000.0 * v for a, v in msg["pose"]["position"].items()}
        return t, msg

    bag = trial(tmp_path, mutate=edit("/right_arm/ee_pose", mm))
    fails(lambda: read_trial(bag, RECIPE), str(bag), "/right_arm/ee_pose message 0", "position_unit: mm")


def test_nan_joint_state(tmp_path):
    def nan(k, t, msg):
        if k == 3:
            msg["position"] = [0.5, math.nan]
        return t, msg

    bag = trial(tmp_path, mutate=edit("/grippers/joint_states", nan))
    fails(lambda: read_trial(bag, RECIPE), str(bag), "/grippers/joint_states message 3", "NaN")


def test_joint_name_missing(tmp_path):
    def rename(k, t, msg):
        msg["name"] = ["right_gripper", "left_finger"]
        return t, msg

    bag = trial(tmp_path, mutate=edit("/grippers/joint_states", rename))
    fails(lambda: read_trial(bag, RECIPE), str(bag), "no position for joint 'left_gripper'", "slots")
