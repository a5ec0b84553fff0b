"""Small helpers shared by the exporters."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def check_destination(path: str | os.PathLike) -> Path:
    """Fail fast, before any work, when ``path`` cannot be written.

    Raises PermissionError naming the path when it is a folder, a component of its folder is a
    file, or no file can be created in the nearest existing folder (tried with a probe file,
    removed at once). (``io_utils.atomic_path`` creates missing folders.)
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
    # os.access says yes to root everywhere, also in /proc or on a read-only mount: try it.
    try:
        fd, probe = tempfile.mkstemp(prefix=".justlmd-probe-", dir=parent)
    except OSError as exc:
        raise PermissionError(
            f"cannot write {path}: files cannot be created in {parent} ({exc.strerror or exc})"
        ) from None
    os.close(fd)
    os.unlink(probe)
    return path
