"""Upload an exported JustLMD dataset folder to the Hugging Face Hub (``justlmd prepare --push-to-hub``).

    plan = upload_plan("justlmd")                       # [(path in repo, bytes)], no network
    push_folder_to_hub("justlmd", "ORG/justlmd")         # create_repo(exist_ok) + upload_folder

What is uploaded is exactly :func:`upload_plan`: every file under the folder except hidden
files and folders (``.cache/``, ``.git/``, ...), passed to ``HfApi.upload_folder`` as an explicit
``allow_patterns`` list, so a dry run and the push agree by construction. The push is one
``upload_folder`` call (huggingface_hub makes it one commit; with ``hf_xet`` a very large folder
is committed in batches and an interrupted upload resumes when the same command is run again).
Every remote ``*.parquet`` that is not in the plan is deleted in the same commit
(``delete_patterns``): a rebuild with fewer shards must not leave stale shards that the card's
``<split>-*`` patterns would still load.

The token comes from huggingface_hub's usual places (``HF_TOKEN``, ``hf auth login``); it is
never read or printed here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

__all__ = [
    "UploadFile",
    "upload_plan",
    "push_folder_to_hub",
    "format_plan",
    "check_repo_id",
    "read_card_configs",
]

#: Remote files the push replaces wholesale (stale shards of an earlier, differently sharded push).
DELETE_PATTERNS = ["*.parquet"]


@dataclass(frozen=True)
class UploadFile:
    path: str  # POSIX path inside the repo (= inside the folder)
    size: int  # bytes


def check_repo_id(repo_id: str) -> str:
    """``ORG/NAME`` (or ``NAME`` for the user's namespace), validated offline; raises ValueError."""
    from huggingface_hub.utils import HFValidationError, validate_repo_id

    try:
        validate_repo_id(repo_id)
    except HFValidationError as exc:
        raise ValueError(f"--push-to-hub {repo_id!r}: not a valid repo id ({exc})") from None
    return repo_id


def read_card_configs(folder: str | Path) -> list[str]:
    """The config names of the ``configs:`` list in ``folder/README.md`` (ValueError when the
    folder is not an export: no card, no YAML front matter or no ``configs``)."""
    card = Path(folder) / "README.md"
    if not card.is_file():
        raise ValueError(f"{folder}: no README.md dataset card (not a `justlmd prepare` export)")
    text = card.read_text(encoding="utf-8")
    parts = text.split("---", 2)
    if not text.startswith("---") or len(parts) < 3:
        raise ValueError(f"{card}: no YAML front matter")
    meta = yaml.safe_load(parts[1]) or {}
    configs = [c.get("config_name") for c in meta.get("configs") or []]
    if not configs:
        raise ValueError(f"{card}: its YAML has no `configs:` list")
    return configs


def upload_plan(folder: str | Path) -> list[UploadFile]:
    """Every file that a push of ``folder`` uploads, sorted by path, with its size.

    Hidden files and anything under a hidden folder are left out (huggingface_hub never
    uploads ``.git/`` or ``.cache/huggingface/`` either). Raises ValueError when the folder is
    not an export (see :func:`read_card_configs`) or holds no Parquet shard.
    """
    root = Path(folder)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: folder not found")
    read_card_configs(root)
    files = []
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if any(part.startswith(".") for part in rel.parts) or not p.is_file() or p.is_symlink():
            continue
        files.append(UploadFile(rel.as_posix(), p.stat().st_size))
    if not any(f.path.endswith(".parquet") for f in files):
        raise ValueError(f"{root}: no Parquet shard to upload")
    return files


def _human(n: int) -> str:
    size = float(n)
    for unit in ("B", "KB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    return f"{n} B"


def format_plan(repo_id: str, plan: list[UploadFile], private: bool) -> str:
    """The dry-run listing: one ``<bytes>  <path>`` line per file and a total."""
    width = max(len(str(f.size)) for f in plan)
    lines = [
        f"would upload {len(plan)} files ({_human(sum(f.size for f in plan))}) to the dataset repo "
        f"{repo_id} ({'private' if private else 'public'} if created), in one upload_folder call; "
        f"remote {', '.join(DELETE_PATTERNS)} files not listed here would be deleted:"
    ]
    lines += [f"  {f.size:>{width}}  {f.path}" for f in plan]
    return "\n".join(lines)


def _pattern(path: str) -> str:
    """An fnmatch pattern matching exactly ``path`` (``*``, ``?`` and ``[`` escaped)."""
    return "".join(f"[{c}]" if c in "*?[" else c for c in path)


def push_folder_to_hub(
    folder: str | Path,
    repo_id: str,
    *,
    private: bool = False,
    token: str | None = None,
    commit_message: str | None = None,
    dry_run: bool = False,
):
    """Create the dataset repo (``exist_ok``) and upload :func:`upload_plan` of ``folder`` to it.

    ``private`` applies when the repo is created (an existing repo keeps its visibility).
    ``dry_run`` touches no network and returns the plan; otherwise returns huggingface_hub's
    ``CommitInfo``.
    """
    check_repo_id(repo_id)
    plan = upload_plan(folder)
    if dry_run:
        return plan
    from huggingface_hub import HfApi

    api = HfApi(token=token)
    url = api.create_repo(repo_id, repo_type="dataset", private=private, exist_ok=True)
    repo = getattr(url, "repo_id", None) or repo_id
    return api.upload_folder(
        repo_id=repo,
        repo_type="dataset",
        folder_path=str(folder),
        allow_patterns=[_pattern(f.path) for f in plan],
        delete_patterns=list(DELETE_PATTERNS),
        commit_message=commit_message or f"Upload JustLMD ({len(plan)} files) with justlmd prepare",
    )
