"""Atomic file writes: a temporary file beside the target, then one rename.

A write that fails or is interrupted leaves the target as it was. The
temporary file is named ``.NAME.partial-HOST-PID-XXXX.tmp``, so a user who
finds one knows what it is (an unfinished write of ``NAME`` by process PID on
HOST). A write killed outright (SIGKILL, power loss) cannot remove its own;
the next write to the same path removes those whose process on this host is
gone. The file gets the mode a plain ``open()`` would give it, 0666 less the
umask, not ``mkstemp``'s 0600, so other users and workers can read it where
the umask lets them.
"""

from __future__ import annotations

import contextlib
import os
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_path", "check_writable", "stale_temporaries"]


def _host() -> str:
    return socket.gethostname().replace("-", "_") or "host"


def _prefix(path: Path) -> str:
    return f".{path.name}.partial-"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return True


def stale_temporaries(path) -> list[Path]:
    """Temporary files of unfinished writes to ``path`` whose process on this host is gone."""
    path = Path(path)
    prefix, host = _prefix(path), _host()
    out = []
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return []
    for entry in entries:
        name = entry.name
        if not (name.startswith(prefix) and name.endswith(".tmp")):
            continue
        parts = name[len(prefix) :].split("-")
        if len(parts) < 3 or parts[0] != host or not parts[1].isdigit():
            continue
        if not _alive(int(parts[1])):
            out.append(entry)
    return out


def check_writable(path) -> Path:
    """Check, before any long computation, that ``path`` can be written; return it.

    Creates missing parent folders. Raises ValueError (naming the path and why) if the
    path is a folder, lies under a regular file, or its folder cannot be written.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a folder; give a file name")
    parent = path.parent
    for above in (parent, *parent.parents):
        if above.exists():
            if not above.is_dir():
                raise ValueError(f"{path}: cannot be written: {above} is a file, not a folder")
            break
    try:
        parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=_prefix(path) + "probe-", suffix=".tmp", dir=parent)
    except OSError as err:
        raise ValueError(f"{path}: cannot be written ({err.strerror or err})") from None
    os.close(fd)
    os.unlink(probe)
    return path


@contextlib.contextmanager
def atomic_path(path) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path`` in one rename.

    On any failure, KeyboardInterrupt included, the temporary file is removed and
    ``path`` is untouched. Stale temporaries of earlier killed writes to ``path`` are
    removed first.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for old in stale_temporaries(path):
        old.unlink(missing_ok=True)
    fd, name = tempfile.mkstemp(
        prefix=f"{_prefix(path)}{_host()}-{os.getpid()}-", suffix=".tmp", dir=path.parent
    )
    os.close(fd)
    tmp = Path(name)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # a writer may have recreated the file
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
