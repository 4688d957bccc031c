"""Writing files so that a reader never sees half of one."""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO


def current_umask() -> int:
    """The process's umask (read from /proc where it can be, so the umask is never changed;
    elsewhere set and restored at once)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _final_mode(target: Path) -> int:
    """The mode ``target`` gets: an existing file's own, else what ``open()`` would give."""
    try:
        st = os.stat(target)
    except OSError:
        return 0o666 & ~current_umask()
    return stat.S_IMODE(st.st_mode)


@contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", *, fsync: bool = False) -> Iterator[IO]:
    """Open a temporary file beside ``path`` for writing; when the block ends without an
    exception it replaces ``path`` in one rename, otherwise it is removed and ``path`` is
    left as it was. ``mode`` is 'w' (text, UTF-8) or 'wb'.

    The file gets the permissions ``open(path, mode)`` would give it: those of the file it
    replaces, else ``0o666`` less the umask. Like ``open()``, it refuses (an ``OSError``
    naming ``path``, before anything is written) a ``path`` that is a folder or an existing
    file that is not writable; an ``OSError`` of the folder (missing, not writable) names it.
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if target.is_dir():
        raise IsADirectoryError(errno.EISDIR, "it is a folder, not a file", str(target))
    if target.exists() and not os.access(target, os.W_OK):
        raise PermissionError(errno.EACCES, "the file is not writable", str(target))
    folder.mkdir(parents=True, exist_ok=True)
    final_mode = _final_mode(target)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise type(exc)(exc.errno, f"cannot create a file in its folder '{folder}': {exc.strerror or exc}",
                        str(target)) from None
    try:
        try:
            os.fchmod(fd, final_mode)
        except BaseException:
            os.close(fd)
            raise
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as f:
            yield f
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def sync_text(path: str | os.PathLike, text: str, *, check: bool) -> bool:
    """A generated text file (UTF-8, ``\\n`` line ends) brought up to date: with ``check`` only
    compared, True when it is missing or differs; otherwise written, and False."""
    target = Path(path)
    if check:
        return not target.is_file() or target.read_text(encoding="utf-8") != text
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(text, encoding="utf-8", newline="\n")
    return False
