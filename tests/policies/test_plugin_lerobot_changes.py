"""The plugin's change to LeRobot's dataset reads gives LeRobot's own samples: every frame of a real converted
dataset (two trials with cameras) with delta-timestamped keys, whole and with one episode selected, equals what
LeRobot's own `_query_hf_dataset` gives; a key that is not a tensor column fails as LeRobot's does; importing the
plugin installs the change, `uninstall` restores LeRobot's code, and an untested LeRobot keeps its own code with one
warning line."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
import torch
from test_policy_lerobot import built_once, record_and_convert

import lerobot_policy_gfvla  # noqa: F401  (installs the change, as LeRobot's plugin discovery does)
from lerobot_policy_gfvla import lerobot_changes
from lerobot_policy_gfvla.lerobot_changes import dataset_reads

pytestmark = pytest.mark.timeout(600)

DELTAS = {"action": [i / 5 for i in range(10)], "observation.state": [-0.2, 0.0]}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, worker_id) -> Path:
    def build(base: Path) -> None:
        record_and_convert(base, 2, "gfvla_sim_trials.yaml")

    return built_once(tmp_path_factory, worker_id, "gfvla_policy_dataset", build) / "data"


def _samples(root: Path, episodes=None) -> list[dict]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/single_hand_move", root=root, episodes=episodes, delta_timestamps=DELTAS)
    return [ds[i] for i in range(len(ds))]


def _assert_same(ours: list[dict], theirs: list[dict]) -> None:
    assert len(ours) == len(theirs) > 0
    for a, b in zip(ours, theirs):
        assert a.keys() == b.keys()
        for key in a:
            if isinstance(a[key], torch.Tensor):
                assert a[key].dtype == b[key].dtype and torch.equal(a[key], b[key]), key
            else:
                assert a[key] == b[key], key


@pytest.mark.parametrize("episodes", [None, [1]], ids=["all episodes", "episode 1 selected"])
def test_samples_equal_lerobots_own(dataset, episodes):
    assert dataset_reads.replaced()  # the plugin's import installed it
    ours = _samples(dataset, episodes)
    lerobot_changes.uninstall()
    try:
        assert not dataset_reads.replaced()
        theirs = _samples(dataset, episodes)
    finally:
        lerobot_changes.install()
    _assert_same(ours, theirs)
    assert ours[0]["action"].shape == (10, 14)  # the chunk was read through the change


def test_a_key_that_is_not_a_tensor_column_fails_as_lerobots_does(dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/single_hand_move", root=dataset, delta_timestamps=DELTAS)
    reader = ds.reader
    with pytest.raises(TypeError) as ours:
        reader._query_hf_dataset({"gf.plan": [0, 1]})
    lerobot_changes.uninstall()
    try:
        with pytest.raises(TypeError) as theirs:
            reader._query_hf_dataset({"gf.plan": [0, 1]})
    finally:
        lerobot_changes.install()
    assert str(ours.value) == str(theirs.value)


def test_an_untested_lerobot_keeps_its_own_code(monkeypatch, caplog):
    lerobot_changes.uninstall()
    try:
        monkeypatch.setattr(lerobot_changes, "installed_version", lambda: "9.9.9")
        with caplog.at_level(logging.WARNING):
            assert lerobot_changes.install() is False
        assert not dataset_reads.replaced()
        lines = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
        assert len(lines) == 1 and "LeRobot 9.9.9" in lines[0] and "0.6.1" in lines[0]
        monkeypatch.undo()
        monkeypatch.setenv("GFVLA_LEROBOT_CHANGES", "0")
        assert lerobot_changes.install() is False and not dataset_reads.replaced()
    finally:
        monkeypatch.delenv("GFVLA_LEROBOT_CHANGES", raising=False)
        lerobot_changes.install()
    assert dataset_reads.replaced()
