"""`gfvla push`: publish a dataset on the Hugging Face Hub through LeRobot's own `LeRobotDataset.push_to_hub`.

Order, so that nothing is sent that the Hub or a reader would refuse: validate the dataset (`gfvla validate`'s
checks; any error refuses the push), check the login and the write access to the repo's namespace, check what
the repo already holds (another format, or data files this dataset lacks, which LeRobot's loader would read
too), then push: LeRobot uploads the folder (videos included) in one commit, pushes its dataset card with
gfvla's description (`gfvla_conversion.hub.dataset_card`) and tags the `v3.0` revision. Every Hub failure
becomes one line naming the repo and the fix: not logged in, no write access, a repo in another format, the
network down.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from gfvla_data.errors import GfvlaError

CODEBASE_VERSION = "v3.0"  # LeRobot's; the tag push_to_hub creates and the format this repo must hold
# What LeRobot's loader reads from a repo beside meta/info.json; a remote file here that the local dataset
# lacks would be loaded with it (LeRobotDataset reads every data/*.parquet), so the push refuses it.
DATASET_DIRS = ("data/", "videos/", "meta/")
REPO_HOUSEKEEPING = {".gitattributes", "README.md"}


@dataclass(frozen=True)
class PushRequest:
    root: Path
    repo_id: str
    private: bool | None = None  # None: the Hub's default (public; an org's own default)
    branch: str | None = None
    tags: tuple[str, ...] = ()
    license: str | None = "apache-2.0"


@dataclass
class PushResult:
    repo_id: str
    revision: str  # the branch pushed to
    commit: str | None  # the commit the revision points at after the push
    url: str
    created: bool  # the repo did not exist before
    files: int  # files under the dataset root that were uploaded
    card: str = field(repr=False, default="")


class PushRefused(GfvlaError):
    """The dataset failed validation; `findings` are the validator's errors."""

    def __init__(self, message: str, findings: list) -> None:
        super().__init__(message)
        self.findings = findings


def validate_for_push(root: Path) -> None:
    from gfvla_conversion.check.validate import validate_dataset

    findings = validate_dataset(root)
    errors = [f for f in findings if f.severity == "error"]
    if errors:
        raise PushRefused(
            f"{root}: {len(errors)} validation error(s), so nothing was pushed; fix them "
            f"('gfvla validate {root}' lists them) and push again",
            errors,
        )


def check_repo_id(repo_id: str) -> tuple[str, str]:
    from gfvla_conversion.hub.dataset_source import parse_repo_id

    parsed = parse_repo_id(repo_id)
    if parsed is None or parsed[1] is not None:
        raise GfvlaError(
            f"--repo-id {repo_id}: not a repo id; pass <user or org>/<name>, e.g. me/letter_L_demos"
        )
    namespace, name = repo_id.split("/", 1)
    return namespace, name


def hub_error(exc: BaseException, repo_id: str, doing: str) -> GfvlaError | None:
    """One line for a Hub failure while `doing` something with `repo_id`; None when it is not a Hub failure."""
    import httpx
    from huggingface_hub.errors import HfHubHTTPError, LocalTokenNotFoundError, OfflineModeIsEnabled

    if isinstance(exc, LocalTokenNotFoundError):
        return GfvlaError(
            f"{repo_id}: not logged in to the Hugging Face Hub; run 'hf auth login' (a token with "
            "write access) or set HF_TOKEN, then push again"
        )
    if isinstance(exc, OfflineModeIsEnabled):
        return GfvlaError(
            f"{repo_id}: HF_HUB_OFFLINE=1 is set, and {doing} needs the Hub; unset it and push again"
        )
    if isinstance(exc, HfHubHTTPError):
        code = exc.response.status_code if exc.response is not None else None
        if code == 401:
            return GfvlaError(
                f"{repo_id}: the Hub refused the token (HTTP 401: not logged in or the token is "
                "invalid/expired); run 'hf auth login --force' or set a valid HF_TOKEN"
            )
        if code == 403:
            return GfvlaError(
                f"{repo_id}: no write access ({doing} refused, HTTP 403); use a token with write "
                "permission for this namespace ('hf auth login') or push to a repo id of your own"
            )
        first = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
        return GfvlaError(f"{repo_id}: {doing} failed on the Hub (HTTP {code}: {first}); try again later")
    if isinstance(exc, (httpx.TransportError, ConnectionError, TimeoutError)):
        return GfvlaError(
            f"{repo_id}: cannot reach the Hugging Face Hub while {doing} (network down? "
            f"{type(exc).__name__}); check the connection and push again"
        )
    return None


def _hub_call(repo_id: str, doing: str, call, *args, **kwargs):
    try:
        return call(*args, **kwargs)
    except Exception as exc:  # noqa: BLE001 -- translated below or re-raised untouched
        err = hub_error(exc, repo_id, doing)
        if err is None:
            raise
        raise err from None


def check_write_access(api, repo_id: str) -> dict:
    """The logged-in account (whoami), refusing a read-only token or a namespace it cannot write to."""
    namespace, _ = check_repo_id(repo_id)
    me = _hub_call(repo_id, "checking the login", api.whoami)
    user = me.get("name")
    token = (me.get("auth") or {}).get("accessToken") or {}
    if token.get("role") == "read":
        raise GfvlaError(
            f"{repo_id}: no write access: the token of {user} is read-only; create a write token "
            "(huggingface.co/settings/tokens) and run 'hf auth login --force'"
        )
    orgs = {o.get("name"): o.get("roleInOrg") for o in me.get("orgs") or []}
    if namespace != user and namespace not in orgs:
        raise GfvlaError(
            f"{repo_id}: no write access: logged in as {user}, who is not a member of {namespace}; "
            f"push to {user}/{repo_id.split('/', 1)[1]} or log in with an account of {namespace}"
        )
    if namespace in orgs and orgs[namespace] == "read":
        raise GfvlaError(
            f"{repo_id}: no write access: {user} has the read role in {namespace}; ask an admin for "
            "write access or push to a repo id of your own"
        )
    return me


def remote_state(api, repo_id: str, branch: str | None, local_files: set[str]) -> tuple[bool, bool]:
    """(exists, has the v3.0 tag). Refuses a repo holding another format, or dataset files this dataset lacks."""
    from huggingface_hub import hf_hub_download
    from huggingface_hub.errors import RepositoryNotFoundError, RevisionNotFoundError

    try:
        api.repo_info(repo_id, repo_type="dataset")
    except RepositoryNotFoundError:
        return False, False
    except Exception as exc:  # noqa: BLE001
        err = hub_error(exc, repo_id, "reading the repo")
        if err is None:
            raise
        raise err from None
    revision = branch
    try:
        files = set(
            _hub_call(
                repo_id,
                "listing the repo",
                api.list_repo_files,
                repo_id,
                repo_type="dataset",
                revision=revision,
            )
        )
    except RevisionNotFoundError:  # a new branch: it starts from the default branch
        revision = None
        files = set(_hub_call(repo_id, "listing the repo", api.list_repo_files, repo_id, repo_type="dataset"))
    refs = _hub_call(repo_id, "listing the repo's tags", api.list_repo_refs, repo_id, repo_type="dataset")
    has_tag = any(t.name == CODEBASE_VERSION for t in refs.tags)
    content = files - REPO_HOUSEKEEPING
    if not content:
        return True, has_tag
    if "meta/info.json" not in content:
        sample = ", ".join(sorted(content)[:3])
        raise GfvlaError(
            f"{repo_id}: the repo exists and holds another format (no meta/info.json; it has {sample}"
            f"{', ...' if len(content) > 3 else ''}); push to a new repo id"
        )
    info_path = _hub_call(
        repo_id,
        "reading its meta/info.json",
        hf_hub_download,
        repo_id,
        "meta/info.json",
        repo_type="dataset",
        revision=revision,
    )
    try:
        version = json.loads(Path(info_path).read_text()).get("codebase_version")
    except (OSError, ValueError):
        version = None
    if version != CODEBASE_VERSION:
        raise GfvlaError(
            f"{repo_id}: the repo exists and holds a LeRobot {version or 'unknown-version'} dataset, "
            f"not {CODEBASE_VERSION}; push to a new repo id (or convert the repo's dataset first)"
        )
    stale = sorted(f for f in content if f.startswith(DATASET_DIRS) and f not in local_files)
    if stale:
        raise GfvlaError(
            f"{repo_id}: the repo holds {len(stale)} dataset file(s) this dataset does not have "
            f"({stale[0]}{', ...' if len(stale) > 1 else ''}); LeRobot would load them with it, so "
            "push to a new repo id or delete them on the Hub first"
        )
    return True, has_tag


def local_files(root: Path) -> set[str]:
    """The files push_to_hub uploads (it ignores images/, the writer's staging folder)."""
    return {
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        if p.is_file() and not p.relative_to(root).as_posix().startswith("images/")
    }


def push_dataset(req: PushRequest) -> PushResult:
    """Validate, check the Hub side, then `LeRobotDataset.push_to_hub` with gfvla's card and tags."""
    from huggingface_hub import HfApi, constants

    from gfvla_conversion.hub.dataset_card import card_description, card_kwargs, card_tags, read_card_facts

    root = Path(req.root)
    check_repo_id(req.repo_id)
    if not (root / "meta" / "info.json").is_file():
        raise GfvlaError(f"{root}: no meta/info.json; pass the root of a LeRobot v3.0 dataset")
    validate_for_push(root)
    if constants.is_offline_mode():
        raise GfvlaError(
            f"{req.repo_id}: HF_HUB_OFFLINE=1 is set, and pushing needs the Hub; unset it and push again"
        )
    api = HfApi()
    check_write_access(api, req.repo_id)
    files = local_files(root)
    exists, has_tag = remote_state(api, req.repo_id, req.branch, files)

    from lerobot.datasets import LeRobotDataset

    facts = read_card_facts(root)
    ds = LeRobotDataset(req.repo_id, root=root, video_backend="pyav")
    if req.branch and not has_tag:
        # LeRobot branches from its codebase-version tag (ds.revision); a repo without that tag yet (a new
        # one) branches from the default branch instead.
        ds.revision = None
    _hub_call(
        req.repo_id,
        "pushing",
        ds.push_to_hub,
        branch=req.branch,
        tags=card_tags(req.tags),
        license=req.license,
        tag_version=True,
        push_videos=True,
        private=req.private,
        **card_kwargs(facts, req.repo_id),
    )
    revision = req.branch or "main"
    info = _hub_call(
        req.repo_id,
        "reading the pushed revision",
        api.repo_info,
        req.repo_id,
        repo_type="dataset",
        revision=revision,
    )
    url = f"{constants.ENDPOINT}/datasets/{req.repo_id}" + (f"/tree/{req.branch}" if req.branch else "")
    return PushResult(
        repo_id=req.repo_id,
        revision=revision,
        commit=getattr(info, "sha", None),
        url=url,
        created=not exists,
        files=len(files),
        card=card_description(facts, req.repo_id),
    )
