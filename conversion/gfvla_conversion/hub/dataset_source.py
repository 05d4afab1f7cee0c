"""Where a dataset argument points: a local folder, or a Hugging Face Hub dataset repo read through LeRobot's cache.

`gfvla validate | view | plot | score | enrich` take either a folder or a repo id (`user/name`, optionally
`user/name@revision`). A repo id is downloaded with `huggingface_hub.snapshot_download` into LeRobot's own
revision-safe cache (`$HF_LEROBOT_HOME/hub`, the `cache_dir` LeRobot's loader uses), so a dataset fetched here
is the one `LeRobotDataset(repo_id)` finds, and the reverse. The default revision is LeRobot's
codebase-version tag (`v3.0`, which `push_to_hub` creates); the commit it resolved to is pinned in
`DatasetSource` and recorded by the commands in what they write. With `HF_HUB_OFFLINE=1` only the cache is
read; a dataset that is not cached there (or only partly, e.g. metadata only) is one line saying so.
"""

from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from gfvla_data.errors import GfvlaError

# LeRobot's CODEBASE_VERSION: the tag `LeRobotDataset.push_to_hub` puts on every pushed dataset and the
# revision its loader asks for by default. Spelled out here because importing lerobot.utils.constants imports torch.
DEFAULT_REVISION = "v3.0"
HUB_URI_PREFIX = "hf://datasets/"
_REPO_ID = re.compile(r"^(?P<repo>[A-Za-z0-9][A-Za-z0-9._-]*/[A-Za-z0-9._-]+)(@(?P<rev>[A-Za-z0-9._/-]+))?$")
_COMMIT = re.compile(r"^[0-9a-f]{40}$")


@dataclass(frozen=True)
class DatasetSource:
    """A dataset's local root, and for a Hub dataset the repo and the commit that root holds."""

    root: Path
    repo_id: str | None = None  # None: a local folder
    revision: str | None = None  # as requested (tag, branch or commit)
    commit: str | None = None  # the commit the snapshot holds (pinned)

    @property
    def is_hub(self) -> bool:
        return self.repo_id is not None

    @property
    def name(self) -> str:
        """A short name for outputs: the repo's name, or the folder's."""
        return self.repo_id.split("/", 1)[1] if self.repo_id else self.root.name

    def to_dict(self) -> dict:
        if not self.is_hub:
            return {"path": str(self.root.resolve())}
        return {
            "repo_id": self.repo_id,
            "revision": self.revision,
            "commit": self.commit,
            "path": str(self.root),
        }

    def __str__(self) -> str:
        return f"{self.repo_id}@{self.commit}" if self.is_hub else str(self.root)


def lerobot_hub_cache() -> Path:
    """LeRobot's `HF_LEROBOT_HUB_CACHE`, computed as lerobot.utils.constants does, at call time."""
    from huggingface_hub import constants

    home = Path(os.getenv("HF_LEROBOT_HOME", Path(constants.HF_HOME) / "lerobot")).expanduser()
    return home / "hub"


def parse_repo_id(text: str) -> tuple[str, str | None] | None:
    """`user/name` or `user/name@rev` (also `hf://datasets/user/name@rev`) -> (repo_id, revision); else None."""
    for prefix in (HUB_URI_PREFIX, "hf:/datasets/"):  # the second: the URI after pathlib collapsed its "//"
        if text.startswith(prefix):
            text = text[len(prefix) :]
            break
    m = _REPO_ID.match(text)
    if not m:
        return None
    return m.group("repo"), m.group("rev")


def resolve_dataset(arg: str | Path, *, announce: bool = True) -> DatasetSource:
    """A dataset argument as given on the command line -> its local root.

    An existing path is a local dataset (the command checks it). Anything else shaped like `user/name[@rev]`
    is a Hub dataset repo: downloaded (or found in the cache) at that revision, default `v3.0`. Anything else
    is returned as a local path, for the command's own "no such dataset" message.
    """
    text = str(arg)
    path = Path(text)
    if path.exists() and not text.startswith(("hf:/", HUB_URI_PREFIX)):
        return DatasetSource(root=path)
    parsed = parse_repo_id(text)
    if parsed is None:
        return DatasetSource(root=path)
    repo_id, revision = parsed
    src = download(repo_id, revision or DEFAULT_REVISION, explicit=revision is not None, local_hint=text)
    if announce:
        print(f"{repo_id}: revision {src.revision} = commit {src.commit} ({src.root})", file=sys.stderr)
    return src


def download(
    repo_id: str, revision: str, *, explicit: bool = True, local_hint: str | None = None
) -> DatasetSource:
    """The whole dataset repo at `revision` in LeRobot's cache (fetched when online); one-line errors."""
    import httpx
    from huggingface_hub import constants, snapshot_download
    from huggingface_hub.errors import (
        GatedRepoError,
        HfHubHTTPError,
        IncompleteSnapshotError,
        LocalEntryNotFoundError,
        RepositoryNotFoundError,
        RevisionNotFoundError,
    )

    where = f"{repo_id}@{revision}"
    # A path-shaped argument that is no folder here is also read as a repo id; say both in the message.
    not_folder = f"no folder {local_hint} here, and " if local_hint and "/" in local_hint else ""
    offline = constants.is_offline_mode()
    try:
        # Offline: the cache only (a commit revision would otherwise still try to list the repo's files).
        root = Path(
            snapshot_download(
                repo_id,
                repo_type="dataset",
                revision=revision,
                cache_dir=lerobot_hub_cache(),
                local_files_only=offline,
            )
        )
    except IncompleteSnapshotError:
        raise GfvlaError(
            f"{where}: only part of the dataset is in the cache ({lerobot_hub_cache()}) and the Hub "
            "cannot be reached; run the command once online to complete it"
        ) from None
    except LocalEntryNotFoundError:
        if offline:
            raise GfvlaError(
                f"{where}: {not_folder}not in the cache ({lerobot_hub_cache()}) while HF_HUB_OFFLINE=1 "
                "is set; unset it to download the dataset, or pass a dataset folder"
            ) from None
        raise GfvlaError(
            f"{where}: {not_folder}the Hub cannot be reached (network down?) and the dataset is not "
            f"cached in {lerobot_hub_cache()}; check the connection and run again"
        ) from None
    except RevisionNotFoundError:
        if not explicit:
            raise GfvlaError(
                f"{where}: the repo has no {DEFAULT_REVISION} tag (LeRobot's push_to_hub tags each "
                f"dataset with its format version); pass {repo_id}@main to read its main branch"
            ) from None
        raise GfvlaError(
            f"{where}: no such revision in the repo; pass a branch, tag or commit it has"
        ) from None
    except GatedRepoError:
        raise GfvlaError(
            f"{where}: a gated dataset; accept its conditions on huggingface.co/datasets/{repo_id} "
            "and log in with 'hf auth login'"
        ) from None
    except RepositoryNotFoundError:
        raise GfvlaError(
            f"{where}: {not_folder}no dataset repo {repo_id} on the Hub (or it is private: log in with "
            "'hf auth login'); pass a dataset folder or an existing repo id"
        ) from None
    except HfHubHTTPError as exc:
        code = exc.response.status_code if exc.response is not None else "?"
        raise GfvlaError(
            f"{where}: the Hub answered HTTP {code} ({str(exc).splitlines()[0][:120]}); try again later"
        ) from None
    except (httpx.TransportError, OSError) as exc:
        first = str(exc).splitlines()[0][:120] if str(exc) else ""
        raise GfvlaError(
            f"{where}: download failed ({type(exc).__name__}: {first}); check the connection and the "
            "disk space, then run again"
        ) from None
    commit = root.name if _COMMIT.match(root.name) else None
    if not (root / "meta" / "info.json").is_file():
        raise GfvlaError(
            f"{where}: the repo holds no meta/info.json, so it is not a LeRobot dataset; pass the repo "
            "id of a LeRobot v3.0 dataset"
        )
    return DatasetSource(root=root, repo_id=repo_id, revision=revision, commit=commit)
