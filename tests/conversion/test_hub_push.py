"""`gfvla push`: LeRobot's own push_to_hub runs with the right arguments and gfvla's card, against a local
stand-in for the Hub at the huggingface_hub boundary (hub_fixtures.FakeHub); every refusal is one line, and
nothing is sent before the checks pass. Not logged in and the network down use the real huggingface_hub (no
token; a closed port)."""

from __future__ import annotations

import json
import shutil
import socket

import pytest
from conftest import one_line_error

from fixtures.hub import FakeHub, folder_files, write_demo_dataset
from gfvla_conversion.hub.hub import PushRefused, PushRequest, push_dataset
from gfvla_data.errors import GfvlaError

pytestmark = pytest.mark.timeout(300)
REPO = "me/letter_demos"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_demo_dataset(tmp_path_factory.mktemp("push") / "demos")


@pytest.fixture
def hub(monkeypatch, tmp_path):
    return FakeHub(user="me", orgs={"lab": "write", "friends": "read"}).install(monkeypatch, tmp_path)


def test_push_runs_lerobots_push_to_hub_with_the_gfvla_card(dataset, hub, capsys):
    from gfvla_cli.main import main
    from gfvla_conversion.hub.dataset_card import build_card

    assert main(["push", str(dataset), "--repo-id", REPO, "--private", "--tags", "letters"]) == 0
    # the checks first, then LeRobot's sequence: create_repo, upload_folder, the card, the version tag
    assert hub.names() == [
        "whoami",
        "repo_info",
        "create_repo",
        "upload_folder",
        "validate_card",
        "upload_file",
        "delete_tag",
        "create_tag",
        "repo_info",
    ]
    assert hub.call("create_repo") == {
        "repo_id": REPO,
        "private": True,
        "repo_type": "dataset",
        "exist_ok": True,
    }
    up = hub.call("upload_folder")
    assert up["folder_path"] == dataset and up["repo_type"] == "dataset" and up["revision"] is None
    assert up["ignore_patterns"] == ["images/"]  # videos included
    assert hub.call("upload_file")["path_in_repo"] == "README.md"
    assert hub.call("create_tag") == {"repo_id": REPO, "tag": "v3.0", "revision": None}
    repo = hub.repos[REPO]
    files = repo.branches["main"]
    local = folder_files(dataset)
    assert set(files) == set(local) | {"README.md"}
    assert any(f.startswith("videos/") and f.endswith(".mp4") for f in files)
    assert all(files[f] == local[f] for f in local)
    card = files["README.md"].decode()
    assert card.strip() == str(build_card(dataset, REPO, tags=["letters"])).strip()
    assert "- gfvla" in card and "- LeRobot" in card and "| `gf.mi` |" in card
    assert repo.tags["v3.0"] == repo.commits["main"] and repo.private
    err = capsys.readouterr().err
    assert f"pushed to {REPO} (created;" in err and repo.commits["main"] in err


def test_push_to_a_branch_and_again_to_the_same_repo(dataset, hub):
    res = push_dataset(PushRequest(root=dataset, repo_id="lab/demos", branch="v1"))
    assert res.created and res.revision == "v1"
    # a new repo has no v3.0 tag yet: the branch starts from main (LeRobot would ask for the tag)
    assert hub.call("create_branch") == {"repo_id": "lab/demos", "branch": "v1", "revision": None}
    assert hub.call("upload_folder")["revision"] == "v1" and hub.call("create_tag")["revision"] == "v1"
    repo = hub.repos["lab/demos"]
    assert "meta/info.json" in repo.branches["v1"] and "meta/info.json" not in repo.branches["main"]
    assert res.commit == repo.commits["v1"] == repo.tags["v3.0"]
    hub.calls.clear()
    again = push_dataset(PushRequest(root=dataset, repo_id="lab/demos", branch="v1"))  # same files: allowed
    assert not again.created and hub.call("create_branch")["revision"] == "v3.0"  # LeRobot's own choice now


def test_an_invalid_dataset_is_refused_with_the_findings_and_nothing_is_sent(dataset, hub, tmp_path, capsys):
    from gfvla_cli.main import main

    bad = tmp_path / "bad"
    shutil.copytree(dataset, bad)
    info = json.loads((bad / "meta" / "info.json").read_text())
    info["total_frames"] += 5
    (bad / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(PushRefused) as exc:
        push_dataset(PushRequest(root=bad, repo_id=REPO))
    assert exc.value.findings and all(f.severity == "error" for f in exc.value.findings)
    assert "\n" not in str(exc.value) and "validation error" in str(exc.value)
    assert main(["push", str(bad), "--repo-id", REPO]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert any("total_frames" in line for line in err[:-1])  # the findings, then one error line
    assert err[-1].startswith("gfvla push: error:") and "nothing was pushed" in err[-1]
    assert hub.calls == []


@pytest.mark.parametrize(
    "setup, repo_id, needles",
    [
        (dict(role="read"), REPO, ["no write access", "read-only"]),
        (dict(), "someone/demos", ["no write access", "not a member of someone", "me/demos"]),
        (dict(), "friends/demos", ["no write access", "read role in friends"]),
        (dict(role="fineGrained", refuse_writes=True), REPO, ["no write access", "HTTP 403"]),
    ],
)
def test_no_write_access_is_one_line(dataset, monkeypatch, tmp_path, setup, repo_id, needles):
    hub = FakeHub(user="me", orgs={"friends": "read"}, **setup).install(monkeypatch, tmp_path)
    one_line_error(
        GfvlaError, lambda: push_dataset(PushRequest(root=dataset, repo_id=repo_id)), repo_id, *needles
    )
    assert "upload_folder" not in hub.names() or not hub.repos[repo_id].branches["main"]


@pytest.mark.parametrize(
    "files, needles",
    [
        ({"train.csv": b"a,b\n"}, ["another format", "no meta/info.json", "train.csv"]),
        (
            {"meta/info.json": json.dumps({"codebase_version": "v2.1"}).encode()},
            ["LeRobot v2.1 dataset", "new repo id"],
        ),
    ],
)
def test_a_repo_in_another_format_is_refused(dataset, hub, files, needles):
    hub.add_repo(REPO, {".gitattributes": b"", **files})
    one_line_error(GfvlaError, lambda: push_dataset(PushRequest(root=dataset, repo_id=REPO)), REPO, *needles)
    assert "upload_folder" not in hub.names()


def test_a_repo_holding_data_files_this_dataset_lacks_is_refused(dataset, hub):
    files = folder_files(dataset)
    files["data/chunk-000/file-001.parquet"] = b"old episodes"
    hub.add_repo(REPO, files, tags=("v3.0",))
    one_line_error(
        GfvlaError,
        lambda: push_dataset(PushRequest(root=dataset, repo_id=REPO)),
        REPO,
        "data/chunk-000/file-001.parquet",
        "LeRobot would load them",
    )
    assert "upload_folder" not in hub.names()


def test_not_logged_in_is_one_line(dataset, monkeypatch, tmp_path):
    from huggingface_hub import constants

    monkeypatch.delenv("HF_TOKEN", raising=False)
    monkeypatch.setattr(constants, "HF_TOKEN_PATH", str(tmp_path / "no_token"))
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    one_line_error(
        GfvlaError,
        lambda: push_dataset(PushRequest(root=dataset, repo_id=REPO)),
        REPO,
        "not logged in",
        "hf auth login",
        "HF_TOKEN",
    )


def test_an_invalid_token_is_one_line(dataset, monkeypatch, tmp_path):
    hub = FakeHub(token_valid=False).install(monkeypatch, tmp_path)
    one_line_error(
        GfvlaError,
        lambda: push_dataset(PushRequest(root=dataset, repo_id=REPO)),
        REPO,
        "HTTP 401",
        "hf auth login --force",
    )
    assert hub.names() == ["whoami"]


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_network_down_is_one_line(dataset, monkeypatch):
    from huggingface_hub import constants

    monkeypatch.setenv("HF_TOKEN", "hf_not_a_real_token")
    monkeypatch.setattr(constants, "ENDPOINT", f"http://127.0.0.1:{_closed_port()}")
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    one_line_error(
        GfvlaError,
        lambda: push_dataset(PushRequest(root=dataset, repo_id=REPO)),
        REPO,
        "cannot reach the Hugging Face Hub",
        "network down",
    )


def test_offline_mode_and_a_bad_repo_id_are_one_line(dataset):
    # the tests run with HF_HUB_OFFLINE=1 (conftest)
    one_line_error(
        GfvlaError, lambda: push_dataset(PushRequest(root=dataset, repo_id=REPO)), "HF_HUB_OFFLINE=1"
    )
    one_line_error(
        GfvlaError,
        lambda: push_dataset(PushRequest(root=dataset, repo_id="no_slash")),
        "--repo-id no_slash",
        "<user or org>/<name>",
    )
