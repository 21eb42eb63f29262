"""Run directories: one process each (an exclusive lock), and "finished" recorded in the directory.

A run directory, a sweep directory and a reproduction's root belong to one process at a time:
:class:`DirectoryLock` holds ``fcntl.flock`` on ``<dir>/.lock`` for as long as the process works
there, so a second process into it is refused at once (``flock`` locks vanish with their
process, so a killed run never leaves a stale lock behind). The lock file is created empty and
stays; only a process that passed every check writes its holder line into it, so a refused
process changes no byte of an existing run. The lock file is opened without following links
(``O_NOFOLLOW``) and must be a regular file: a ``.lock`` that is a link, a directory or
unwritable is refused naming it, and nothing is written through it.

A finished run says so itself: ``finished.json`` holds the iterations it ran and the settings
a checkpoint checks (:func:`egr_gp.training.checkpoint.frozen_config`), written after the
evaluation, the last thing a run does. ``resume=auto`` reads it to leave a finished run alone.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import stat
import time
from pathlib import Path
from typing import Any

LOCK_NAME = ".lock"
FINISHED_NAME = "finished.json"
# files whose presence means a directory holds a run
RUN_FILES = ("metrics.csv", "config.yaml", "checkpoints/last.pt", FINISHED_NAME)

# locks this process holds, by resolved directory (flock is per open file: a second flock from
# the same process on a new descriptor would conflict with the first)
_HELD: dict[Path, DirectoryLock] = {}


class LockedError(RuntimeError):
    """The directory cannot be this process's: another holds it, or its lock file cannot be
    taken (not a regular file, no permission); the message names it."""


def holds_run(directory: Path) -> bool:
    return any((directory / f).exists() for f in RUN_FILES)


class DirectoryLock:
    """An exclusive lock of ``directory`` for this process (see the module docstring).

    Args:
        directory: the directory (created if missing; :attr:`created` says whether it was).
        what: how error messages name it ("run directory", "sweep directory", ...).
    """

    def __init__(self, directory: str | Path, what: str = "run directory") -> None:
        self.directory = Path(directory)
        self.what = what
        self.created = False
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> DirectoryLock:
        """Take the lock or raise :class:`LockedError` naming the directory and its holder."""
        key = self.directory.resolve()
        if key in _HELD:  # this process holds it already (egr-train's main and its run)
            return _HELD[key]
        self.created = not self.directory.exists()
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise LockedError(
                f"cannot create the {self.what} {self.directory} ({e.strerror})"
            ) from None
        fd = self._open_lock_file()
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise LockedError(
                f"{self.directory} is in use by another process ({holder(self.directory)}); "
                f"one {self.what} belongs to one process: wait for it to end, or choose another"
            ) from None
        self._fd = fd
        _HELD[key] = self
        return self

    def _open_lock_file(self) -> int:
        """The lock file's descriptor: created if missing, never through a link, a regular file
        (else a LockedError naming it; a directory this lock created is removed again)."""
        path = self.directory / LOCK_NAME
        flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
        try:
            fd = os.open(path, flags, 0o644)
        except OSError as e:
            self._remove_created()
            why = {
                errno.ELOOP: "is a symbolic link",
                errno.EISDIR: "is a directory",
            }.get(e.errno, f"cannot be opened ({e.strerror})")
            raise LockedError(
                f"cannot lock the {self.what} {self.directory}: {path} {why}; the lock file must "
                "be a regular file this process can write (remove it, or choose another directory)"
            ) from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise LockedError(
                f"cannot lock the {self.what} {self.directory}: {path} is not a "
                "regular file (remove it, or choose another directory)"
            )
        return fd

    def _remove_created(self) -> None:
        if self.created:
            try:
                self.directory.rmdir()
            except OSError:
                pass

    def stamp(self, note: str = "") -> None:
        """Write this process as the holder (once every check has passed)."""
        if self._fd is None:
            raise RuntimeError(f"{self.directory}: stamp() without the lock")
        line = f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%F %T')}"
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"{line}{': ' + note if note else ''}\n".encode(), 0)

    def release(self) -> None:
        if self._fd is None:
            return
        _HELD.pop(self.directory.resolve(), None)
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None

    def discard(self) -> None:
        """Release, and remove the directory again if this lock created it and nothing but the
        lock file (and empty files, such as an unused log) is in it: a refused run leaves no new
        directory behind."""
        self.release()
        if not self.created:
            return
        entries = list(self.directory.iterdir()) if self.directory.is_dir() else []
        if all(p.is_file() and (p.name == LOCK_NAME or p.stat().st_size == 0) for p in entries):
            for p in entries:
                p.unlink(missing_ok=True)
            try:
                self.directory.rmdir()
            except OSError:  # something appeared meanwhile: leave it
                pass

    def __enter__(self) -> DirectoryLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def holder(directory: Path) -> str:
    """Who holds ``directory``'s lock: the pid from ``/proc/locks`` (Linux) with its command
    line, else what the holder wrote into the lock file."""
    path = Path(directory) / LOCK_NAME
    try:
        inode = path.stat().st_ino
        for line in Path("/proc/locks").read_text().splitlines():
            fields = line.split()
            if "FLOCK" in fields and len(fields) > 5 and fields[5].endswith(f":{inode}"):
                pid = fields[4]
                try:
                    raw = Path(f"/proc/{pid}/cmdline").read_bytes()
                    cmd = raw.replace(b"\0", b" ").decode(errors="replace").strip()
                except OSError:
                    cmd = ""
                return f"pid {pid}" + (f": {cmd[:160]}" if cmd else "")
    except OSError:
        pass
    try:
        text = path.read_text().strip()
    except OSError:
        text = ""
    return text or "holder unknown"


def write_finished(directory: Path, iterations: int, frozen: dict[str, Any]) -> Path:
    """Record that the run in ``directory`` finished ``iterations`` iterations with the frozen
    settings ``frozen`` (written through a temporary file and a rename)."""
    path = Path(directory) / FINISHED_NAME
    tmp = path.with_name(path.name + ".tmp")
    record = {"iterations": iterations, "finished": time.strftime("%F %T"), "config": frozen}
    tmp.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)
    return path


def read_finished(directory: Path) -> dict[str, Any] | None:
    """The finished record of ``directory``, None if the run has none; a record that is not
    one raises ValueError naming the file."""
    path = Path(directory) / FINISHED_NAME
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path} is not a readable finished record ({e})") from None
    ok = isinstance(record, dict) and isinstance(record.get("iterations"), int)
    if not ok or not isinstance(record.get("config"), dict):
        raise ValueError(f"{path} is not a finished record (iterations and config expected)")
    return record
