"""A lock file of our own beside a results file: one writer at a time.

HDF5's own file locking is not enough: ``h5py.File(path, "w")`` truncates the file *before*
HDF5 takes its lock (so ``--overwrite`` could destroy a file a live run is writing), and with
``HDF5_USE_FILE_LOCKING=FALSE`` -- common on NFS/Lustre clusters -- there is no lock at all.
Every writer of a results file (:func:`clearance.io.storage.create_results`,
``open_results(..., "a")``) therefore first takes :class:`ResultsLock` on ``FILE.lock``:

* the lock file is created with ``O_CREAT | O_EXCL`` and holds one JSON line with the owner's
  pid, host name, start time and command line;
* while it holds the lock, the owner also keeps an exclusive ``flock`` on it (released by the
  kernel when the process dies, however it dies);
* a lock file found on disk is **stale** -- and taken over -- only when its owner ran on this
  host and nobody holds its ``flock`` (on a file system without flock: that pid is gone).  A
  lock of another host is never taken over (its pid cannot be checked from here): the message
  says which host and pid hold it and that the lock file may be deleted once that run is known
  to be dead;
* the lock file is removed when the owner releases it (``close``, ``mark_complete``, the end of
  the run, Ctrl-C); after a SIGKILL it stays and the next run takes it over as stale.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

from clearance.errors import StorageError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

__all__ = ["LockHeldError", "ResultsLock", "lock_path", "raise_if_held", "read_owner"]

#: A lock file that is still empty after this long was left by a writer that died between
#: creating and filling it.
_EMPTY_GRACE_S = 10.0


class LockHeldError(StorageError):
    """The results file is being written by another live process (its lock file is held)."""


def lock_path(path: str | Path) -> Path:
    """``FILE.lock`` beside ``FILE``."""
    p = Path(path)
    return p.with_name(p.name + ".lock")


def read_owner(path: str | Path) -> dict[str, Any] | None:
    """The owner record of the lock of results file ``path``, or None without a lock file
    (``{}`` when the lock file cannot be parsed)."""
    lp = lock_path(path)
    try:
        text = lp.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return None
    except OSError:
        return {}
    try:
        d = json.loads(text)
    except ValueError:
        return {}
    return d if isinstance(d, dict) else {}


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    except OverflowError:
        return False
    return True


_GOT, _BUSY, _NO_FLOCK = "got", "busy", "unsupported"


def _flock(fd: int) -> str:
    """Try an exclusive, non-blocking flock: ``"got"``, ``"busy"`` (a live process holds it)
    or ``"unsupported"`` (no flock here, e.g. some NFS setups: the pid record decides)."""
    if fcntl is None:
        return _NO_FLOCK
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return _BUSY
    except OSError:
        return _NO_FLOCK
    return _GOT


def _stale(owner: dict[str, Any], flock: str) -> bool:
    """Whether a lock file whose flock we could take (or that has none) belongs to a dead
    writer: its owner ran on this host and either the flock was free (the kernel drops it
    when its holder dies, however it dies) or, without flock, its pid is gone."""
    if owner.get("host") != socket.gethostname():
        return False  # another host's pid cannot be checked from here
    if flock == _GOT:
        return True
    pid = owner.get("pid")
    return not (isinstance(pid, int) and pid != os.getpid() and _pid_alive(pid))


def raise_if_held(path: str | Path) -> None:
    """Raise :class:`LockHeldError` when another live process holds the lock of results file
    ``path`` (a read-only probe: nothing is created or changed)."""
    lk = ResultsLock(path)
    try:
        fd = os.open(lk.lock_file, os.O_RDONLY)
    except FileNotFoundError:
        return
    except OSError:
        raise lk._held_message(read_owner(path) or {}) from None
    try:
        state = _flock(fd)
    finally:
        os.close(fd)  # drops the probe's flock, if it got one
    owner = read_owner(path) or {}
    if state == _BUSY or (owner and not _stale(owner, state)):
        raise lk._held_message(owner)


class ResultsLock:
    """The lock of one results file; :meth:`acquire` it before any write.

    Parameters
    ----------
    path
        The results file (the lock is ``path + ".lock"``).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.lock_file = lock_path(self.path)
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def _record(self) -> bytes:
        return (json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                            "command": " ".join(sys.argv)[:500]}) + "\n").encode("utf-8")

    def _write_record(self, fd: int) -> None:
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, self._record())
        os.fsync(fd)

    def _held_message(self, owner: dict[str, Any]) -> LockHeldError:
        who = (f"process {owner.get('pid', '?')} on {owner.get('host', '?')} (since "
               f"{owner.get('started_utc', '?')})") if owner else "another process"
        return LockHeldError(
            f"{self.path}: is being written by {who}; refused, nothing was changed (lock file "
            f"{self.lock_file}; delete it only if that run is known to be dead)")

    def acquire(self) -> ResultsLock:
        """Take the lock or raise :class:`LockHeldError` (one line: who holds it).

        Raises
        ------
        LockHeldError
            A live process (or one on another host) holds the lock.
        StorageError
            The lock file cannot be created (e.g. a read-only directory or a full disk).
        """
        if self._fd is not None:
            return self
        try:
            self.lock_file.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageError(f"{self.path}: cannot create its directory: "
                               f"{exc.strerror or exc}") from None
        for _attempt in range(5):
            try:
                fd = os.open(self.lock_file, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o644)
            except FileExistsError:
                fd = self._take_over()
                if fd is None:
                    continue  # the lock file vanished or changed meanwhile: try again
                self._fd = fd
                return self
            except OSError as exc:
                raise StorageError(f"{self.path}: cannot create the lock file {self.lock_file}: "
                                   f"{exc.strerror or exc}") from None
            try:
                if _flock(fd) == _BUSY:  # someone took over our brand-new file: theirs now
                    os.close(fd)
                    continue
                self._write_record(fd)
            except OSError as exc:
                os.close(fd)
                self._unlink_if_ours()
                raise StorageError(f"{self.path}: cannot write the lock file {self.lock_file}: "
                                   f"{exc.strerror or exc}") from None
            self._fd = fd
            return self
        raise self._held_message(read_owner(self.path) or {})

    def _take_over(self) -> int | None:
        """Open an existing lock file; return its fd (now ours) if it is stale, None if it
        disappeared meanwhile; raise :class:`LockHeldError` if it is held."""
        try:
            fd = os.open(self.lock_file, os.O_RDWR)
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise StorageError(f"{self.path}: cannot open the lock file {self.lock_file}: "
                               f"{exc.strerror or exc}") from None
        try:
            state = _flock(fd)
            if state == _BUSY:
                raise self._held_message(read_owner(self.path) or {})
            # we hold the flock of this inode; is it still the lock file's inode?
            try:
                if os.fstat(fd).st_ino != os.stat(self.lock_file).st_ino:
                    os.close(fd)
                    return None
            except FileNotFoundError:
                os.close(fd)
                return None
            owner = read_owner(self.path) or {}
            if not owner:
                age = time.time() - os.fstat(fd).st_mtime
                if age < _EMPTY_GRACE_S:  # being created right now by someone else
                    raise self._held_message({})
            elif not _stale(owner, state):
                raise self._held_message(owner)
            self._write_record(fd)
            return fd
        except BaseException:
            try:
                os.close(fd)
            except OSError:
                pass
            raise

    def _unlink_if_ours(self) -> None:
        owner = read_owner(self.path)
        if owner is not None and owner.get("pid") in (os.getpid(), None):
            try:
                self.lock_file.unlink()
            except OSError:
                pass

    def release(self) -> None:
        """Remove the lock file and drop the flock (no-op when not held)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            self._unlink_if_ours()
        finally:
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> ResultsLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __del__(self) -> None:  # a lock is never left held by a forgotten object
        try:
            self.release()
        except Exception:
            pass
