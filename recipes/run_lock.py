"""One writer per output folder: an exclusive lock file that names its holder.

A training run folder and a pipeline folder each take `<folder>/.lock` for as long
as something writes there. A second writer is refused at once (no waiting: two runs
into one folder are a mistake, not a queue), with the holder's pid in the message.

`fcntl.flock` does the locking, so the kernel releases the lock when its holder
dies, even by SIGKILL: a lock file left by a killed run is stale by construction
and the next writer simply takes it over. The pid written inside is only for the
message. The holder removes the file when it is done; the unlink happens while the
lock is still held, and a taker checks that the file it locked is still the one
at the path, so a writer that raced with the removal retries instead of holding
a lock on a deleted file.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from .errors import InputError

LOCK_NAME = ".lock"


class OutFolderError(InputError):
    """An output folder that cannot be written: a file is in the way, or another writer holds it."""


class FolderBusy(OutFolderError):
    """Another live process holds the folder's lock."""

    def __init__(self, folder: Path, pid: int | None):
        self.folder, self.pid = folder, pid
        holder = f"pid {pid}" if pid else "a process whose pid is not written yet"
        super().__init__(f"{folder} is being written by another process ({holder}); "
                         "wait for it to finish, or pick another output folder")


def check_out_folder(path: str | Path, flag: str = "--out") -> Path:
    """`path` as a folder that can be created or written into; refuses a file in the way (nothing is created)."""
    path = Path(path)
    if (path.exists() or path.is_symlink()) and not path.is_dir():
        raise OutFolderError(f"{flag} {path} names an existing file, not a folder")
    _check_parents(path, flag)
    return path


def check_out_file(path: str | Path, flag: str = "--out") -> Path:
    """`path` as a file that can be (re)written: refuses a folder at `path` or a file among its parents."""
    path = Path(path)
    if path.is_dir():
        raise OutFolderError(f"{flag} {path} names an existing folder, not a file")
    _check_parents(path, flag)
    return path


def _check_parents(path: Path, flag: str) -> None:
    for p in path.parents:
        if p.exists() or p.is_symlink():
            if not p.is_dir():
                raise OutFolderError(f"{flag} {path} lies under {p}, which is a file")
            return


@contextlib.contextmanager
def hold_folder(folder: str | Path, flag: str = "--out") -> Iterator[Path]:
    """Create `folder` if needed and hold its lock for the `with` body; raise FolderBusy if another holds it."""
    folder = check_out_folder(folder, flag)
    created = [p for p in (folder, *folder.parents) if not p.exists()]  # innermost first
    lock = folder / LOCK_NAME
    fd = _acquire(lock, folder, flag)
    try:
        yield folder
    finally:
        with contextlib.suppress(FileNotFoundError):
            lock.unlink()  # still holding the lock: no other writer can be between its open and flock
        os.close(fd)
        try:  # input refused inside the lock leaves no empty folders behind
            for p in created:
                p.rmdir()
        except OSError:
            pass  # not empty: the run wrote something


def _acquire(lock: Path, folder: Path, flag: str) -> int:
    while True:
        try:
            folder.mkdir(parents=True, exist_ok=True)  # again after a holder removed its empty folder
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except FileNotFoundError:
            continue
        except OSError as e:
            raise OutFolderError(f"{flag} {folder}: cannot create the folder or its lock file ({e.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            pid = _read_pid(fd)
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EACCES):
                raise FolderBusy(folder, pid) from None
            raise OutFolderError(f"{folder}: cannot lock it ({e.strerror})") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # the holder removed the file between our open and flock: lock the new one
            os.close(fd)
            continue
        os.ftruncate(fd, 0)  # a stale file of a killed holder: its pid is no longer true
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        return fd


def _read_pid(fd: int) -> int | None:
    try:
        return int(os.pread(fd, 32, 0).decode().strip())
    except (OSError, ValueError):
        return None
