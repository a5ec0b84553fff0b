"""Small helpers shared by the exporters."""

from __future__ import annotations

import os
from pathlib import Path


def check_destination(path: str | os.PathLike) -> Path:
    """Fail fast, before any work, when ``path`` cannot be written.

    Raises PermissionError naming the path when a component of its folder is a file, or the
    nearest existing folder is not writable. (``io_utils.atomic_path`` creates missing folders.)
    """
    path = Path(path)
    if path.is_dir():
        raise PermissionError(f"cannot write {path}: it is a folder")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise PermissionError(f"cannot write {path}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise PermissionError(f"cannot write {path}: the folder {parent} is not writable")
    return path
