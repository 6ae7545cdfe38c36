"""One writer per directory: an exclusive advisory lock held for a process's lifetime.

Every writer of a run directory (``capswim run``, ``--resume``, a sweep's
case), of a sweep directory (``capswim sweep``) and of a critical-search
directory (``capswim critical``) holds an exclusive ``fcntl.flock`` on the
file :data:`LOCK_FILE` in that directory while it writes. The kernel drops
the lock when the process ends, however it ends (a SIGKILL included), so a
lock is never stale; the file itself stays (removing it would let a third
process lock a new file while a second still waits on the old one), and
holds the process id of the last holder. A second writer fails at once with
:class:`DirectoryLocked` (a bad-input error, exit status 2), naming the
directory and the process that holds it.

Where ``fcntl`` is missing (not POSIX) no lock is taken.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator

from .io import LOCK_FILE, RunDirectoryError

try:                                     # POSIX only
    import fcntl
except ImportError:                      # pragma: no cover - Windows
    fcntl = None

__all__ = ["LOCK_FILE", "DirectoryLocked", "hold", "holder", "taken"]

class DirectoryLocked(RunDirectoryError):
    """Another process writes the directory: ``directory`` and its ``pid`` (None if unknown)."""

    def __init__(self, directory: Path, pid: int | None, what: str):
        who = f"process {pid}" if pid is not None else "another process"
        super().__init__(
            f"{what} {str(directory)!r} is in use: {who} holds its lock "
            f"({LOCK_FILE}); two processes must not write one directory: wait for that one "
            f"to finish (or stop it), then run this command again")
        self.directory, self.pid = directory, pid


def holder(directory: str | os.PathLike) -> int | None:
    """The process id written in ``directory``'s lock file (the last holder), or None."""
    try:
        text = (Path(directory) / LOCK_FILE).read_text(encoding="ascii", errors="replace")
        return int(text.split()[0])
    except (OSError, ValueError, IndexError):
        return None


@contextlib.contextmanager
def hold(directory: str | os.PathLike, what: str = "directory") -> Iterator[Path]:
    """Hold the exclusive lock of ``directory`` (an existing folder) for the ``with`` block.

    Raises :class:`DirectoryLocked` at once when another process (or another
    open of the same file in this process) holds it; ``what`` names the
    directory in the message ("run directory", "sweep directory", ...).
    RunDirectoryError when the lock file cannot be opened.
    """
    directory = Path(directory)
    if fcntl is None:                    # pragma: no cover - not POSIX
        yield directory / LOCK_FILE
        return
    path = directory / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
    except OSError as exc:
        raise RunDirectoryError(f"cannot lock {what} {str(directory)!r}: cannot open "
                                f"{str(path)!r}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DirectoryLocked(directory, holder(directory), what) from None
        except OSError:                  # a file system without flock (ENOLCK): no lock
            pass
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        yield path
    finally:
        os.close(fd)                     # closing the descriptor releases the lock


@contextlib.contextmanager
def taken(stack: contextlib.ExitStack, directory: str | os.PathLike, what: str = "directory",
          *, missing_ok: bool = False) -> Iterator[None]:
    """Take ``directory``'s lock into ``stack`` (held until the stack closes) for the work
    that follows; the block's own exception closes the stack, releasing the lock at once.
    ``missing_ok``: a directory that does not exist is not locked (the block says why)."""
    try:
        if not (missing_ok and not Path(directory).is_dir()):
            stack.enter_context(hold(directory, what))
        yield
    except BaseException:
        stack.close()
        raise
