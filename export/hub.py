"""`export lerobot --push-to-hub ORG`: each shard of a finished export uploaded as a Hub dataset repo.

As `LeRobotDataset.push_to_hub` does it: `create_repo(repo_type="dataset", exist_ok=True)`,
`upload_folder` of the shard's folder, then the shard's codebase version (`meta/info.json`, e.g. `v3.0`)
as a tag, replaced where the repo already had it. The Hub client is passed in (`huggingface_hub.HfApi`
or a test's stand-in), so this module imports no network code.
"""

import contextlib
import json
import re
from pathlib import Path
from typing import Any, Final, Protocol

from export.errors import ExportError

# Hub repo names: letters, digits, '-', '_', '.'; no '--' or '..'; at most 96 characters
_REPO_PART: Final = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9._-]*[A-Za-z0-9])?")
REPO_NAME_MAX: Final = 96


class HubApi(Protocol):
    """The calls of `huggingface_hub.HfApi` a push makes."""

    def create_repo(self, repo_id: str, *, repo_type: str, exist_ok: bool, **kwargs: Any) -> Any: ...
    def upload_folder(self, *, repo_id: str, folder_path: str | Path, repo_type: str, **kwargs: Any) -> Any: ...
    def delete_tag(self, repo_id: str, *, tag: str, repo_type: str, **kwargs: Any) -> Any: ...
    def create_tag(self, repo_id: str, *, tag: str, repo_type: str, **kwargs: Any) -> Any: ...


class HubPushError(ExportError):
    """An upload failed (network, credentials, the Hub refused); the export itself is whole and kept."""


def _valid_part(text: str) -> bool:
    return bool(_REPO_PART.fullmatch(text)) and ".." not in text and "--" not in text


def check_org(org: str) -> None:
    """`--push-to-hub ORG`: a Hub user or organisation name, checked before anything is exported."""
    if not _valid_part(org) or len(org) > REPO_NAME_MAX:
        raise ExportError(
            f"--push-to-hub {org!r}: a Hub user or organisation name is letters, digits, '-', '_' and '.' "
            f"(no '--' or '..', at most {REPO_NAME_MAX} characters)"
        )


def repo_id(org: str, name: str, shard: str) -> str:
    """`ORG/<export name>-<shard>`, refused where the Hub would refuse the name."""
    repo = f"{name}-{shard}"
    if not _valid_part(repo) or len(repo) > REPO_NAME_MAX:
        raise ExportError(
            f"{repo!r}: not a Hub repo name (letters, digits, '-', '_', '.'; no '--' or '..'; at most "
            f"{REPO_NAME_MAX} characters): export with a shorter --name"
        )
    return f"{org}/{repo}"


def _codebase_version(folder: Path) -> str:
    try:
        return str(json.loads((folder / "meta" / "info.json").read_text())["codebase_version"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ExportError(f"{folder / 'meta' / 'info.json'}: no codebase_version to tag the upload with") from exc


def push_export(api: HubApi, root: Path, name: str, org: str, shards: list[str]) -> list[str]:
    """Upload every shard folder `root/<shard>` to `ORG/<name>-<shard>`, tagged with its codebase
    version; returns the repo ids. Names and files are checked for every shard before the first upload;
    a failed call raises HubPushError naming the repo."""
    planned = [(repo_id(org, name, shard), root / shard) for shard in shards]
    tags = [_codebase_version(folder) for _, folder in planned]
    for (repo, folder), tag in zip(planned, tags, strict=True):
        try:
            _push_one(api, repo, folder, tag)
        except ExportError:
            raise
        except Exception as exc:  # the client's errors: httpx, HfHubHTTPError, OSError, a missing token, …
            raise HubPushError(
                f"--push-to-hub: uploading {folder} to {repo} failed: {type(exc).__name__}: {exc} "
                "(the export is whole and kept; rerun with --push-to-hub to upload it)"
            ) from exc
    return [repo for repo, _ in planned]


def _push_one(api: HubApi, repo: str, folder: Path, tag: str) -> None:
    from huggingface_hub.errors import RevisionNotFoundError

    api.create_repo(repo, repo_type="dataset", exist_ok=True)
    api.upload_folder(repo_id=repo, folder_path=folder, repo_type="dataset")
    with contextlib.suppress(RevisionNotFoundError):  # as LeRobot: the tag moves to the newest upload
        api.delete_tag(repo, tag=tag, repo_type="dataset")
    api.create_tag(repo, tag=tag, repo_type="dataset")
