"""One live run per output folder: a lock file, and the clean-up of stale temporaries.

The lock is ``<folder>/.pysph_frac.lock``, created exclusively (``O_EXCL``) and holding
the PID and host name of the run.  A second run, or a ``--resume``, into the folder of a
live run is refused; a lock whose process is gone (killed, crashed) is stale and is
taken over.  Once the lock is held no other process writes into the folder, so every
``.*.tmp`` there is the leftover of a killed writer and is removed.
"""

from __future__ import annotations

import errno
import logging
import os
import socket
from pathlib import Path
from types import TracebackType

log = logging.getLogger(__name__)

LOCK_NAME = ".pysph_frac.lock"


class FolderLocked(RuntimeError):
    """The output folder belongs to a live run."""

    def __init__(self, folder: Path, pid: int, host: str) -> None:
        super().__init__(f"{folder} is in use by a live run (PID {pid} on {host}); wait for "
                         "it to finish, stop it, or use another output folder")
        self.folder, self.pid, self.host = folder, pid, host

    def __reduce__(self) -> tuple[type, tuple[Path, int, str]]:
        # rebuilt from its own arguments when unpickled (a sweep worker's error crosses
        # processes; the default rebuilds from the message alone and fails)
        return type(self), (self.folder, self.pid, self.host)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError as exc:
        return exc.errno == errno.EPERM      # exists, owned by someone else
    return True


class RunLock:
    """Context manager holding the lock of ``folder`` (which must exist)."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.held = False

    def acquire(self) -> None:
        me = f"{os.getpid()} {socket.gethostname()}\n"
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                pid, host = self._owner()
                if pid is not None and pid != os.getpid() and host == socket.gethostname() \
                        and _alive(pid):
                    raise FolderLocked(self.folder, pid, host) from None
                if pid is not None and host not in (None, socket.gethostname()):
                    # another machine's run on a shared file system: cannot be checked
                    raise FolderLocked(self.folder, pid, host) from None
                log.warning("removing the stale lock %s (PID %s is gone)", self.path, pid)
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w", encoding="ascii") as fh:
                fh.write(me)
            self.held = True
            return
        raise FolderLocked(self.folder, -1, "?")   # pragma: no cover - a lost race twice

    def _owner(self) -> tuple[int | None, str | None]:
        try:
            text = self.path.read_text(encoding="ascii").split()
            return int(text[0]), (text[1] if len(text) > 1 else None)
        except (OSError, ValueError, IndexError):
            return None, None

    def release(self) -> None:
        if self.held:
            pid, _ = self._owner()
            if pid == os.getpid():
                self.path.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()


def remove_stale_temporaries(folder: str | os.PathLike[str]) -> list[Path]:
    """Delete the ``.*.tmp`` files of killed writers in ``folder`` (call with the lock
    held); returns what was removed."""
    removed = []
    for p in Path(folder).glob(".*.tmp"):
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            pass
    if removed:
        log.info("removed %d stale temporary file(s) in %s", len(removed), folder)
    return removed


__all__ = ["RunLock", "FolderLocked", "remove_stale_temporaries", "LOCK_NAME"]
