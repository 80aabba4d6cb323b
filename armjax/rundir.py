"""A run directory's safety on shared and failing storage: one writer at a
time, files that are whole or absent, and write failures told in one line.

* `RunLock(run_dir).acquire()`: an advisory `fcntl.flock` on `<run>/.lock`,
  taken before the run writes anything else. The kernel releases it when its
  process ends, however it ends, so a lock is never held by a process that is
  gone. The file records the holder (pid, host, start), for the error a
  second process gets; a record still there when the lock is free was left by
  a process that died (SIGKILL, a lost node) and is taken over with one line.
  On NFS, Linux turns `flock` into the server's byte-range locks, which every
  client sees; a mount whose locks stay on this host (`nolock`,
  `local_lock=flock|all`) gets a warning, and one without lock support
  (ENOLCK) trains on unguarded, with a warning.
* `write_atomic(path, text)`: a temporary file in the same directory, fsync,
  then `os.replace`, so a reader (or a resume after a kill) sees the old file
  or the new one, never half of one.
* `disk_failure(exc)`: the (errno, path) of a full disk, a read-only file
  system, a quota, an I/O error, a refused permission or a stale NFS handle
  anywhere in an exception's chain, including the text of TensorStore's
  errors (Orbax's writes), which are not OSErrors.

Pure Python: nothing here imports the rest of the package.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import fcntl
import json
import os
import re
import socket
import sys
from pathlib import Path
from typing import Iterator

LOCK_FILE = ".lock"
# what the disk, not the run, refuses: the errors a write failure names
# (ESTALE: an NFS file handle gone stale, the directory removed or replaced
# by another client, or the export remounted)
WRITE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EIO, errno.EACCES, errno.ESTALE)
# what to do once each is fixed
REMEDY = {errno.ENOSPC: "once space is freed", errno.EDQUOT: "once usage is below the quota",
          errno.EROFS: "once the file system is writable again", errno.EIO: "once the storage is back",
          errno.EACCES: "once the directory is writable for this user",
          errno.ESTALE: "once the NFS mount is fresh again (remount it; check no other host removed the run)"}
MOUNTS = Path("/proc/self/mounts")
# NFS mount options under which flock() locks are this host's alone: a
# process on another client does not see them
LOCAL_LOCK_OPTIONS = ("nolock", "local_lock=flock", "local_lock=all")


class RunDirLocked(RuntimeError):
    """Another live process holds the run directory's lock; the message names it."""


def _holder_text(record: dict) -> str:
    return f"pid {record.get('pid', '?')} on host {record.get('host', '?')}, since {record.get('started', '?')}"


class RunLock:
    """The lock of one run directory, held by this process until `release()`."""

    def __init__(self, run_dir: Path):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> "RunLock":
        """Takes the lock (the directory must exist) or raises RunDirLocked naming the holder.

        The file is checked to be the one at the path once locked: a process
        that removed the directory (a failed start) leaves a lock on a file
        that no longer exists, which must not count."""
        for _ in range(5):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                record = _read_record(fd)
                os.close(fd)
                raise RunDirLocked(
                    f"{self.run_dir} is in use by another training process ({_holder_text(record)}); let it "
                    f"finish, or use another run_name. If that process is gone with its host, delete "
                    f"{self.path}") from None
            except OSError as e:
                if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                    os.close(fd)
                    raise
                # some FUSE and old NFS mounts lock nothing: train on, unguarded
                print(f"warning: {self.run_dir}: this file system does not support locks "
                      f"({errno.errorcode[e.errno]}); a second process on this directory would not be stopped",
                      file=sys.stderr)
            if _same_file(fd, self.path):
                self._fd = fd
                option = local_locks_only(self.run_dir)
                if option is not None:
                    print(f"warning: {self.run_dir} is on NFS mounted with {option}: its lock keeps out other "
                          f"processes on this host only, not those of other hosts", file=sys.stderr)
                self._take_over(_read_record(fd))
                return self
            os.close(fd)  # locked a file that was removed meanwhile: try the one there now
        raise RunDirLocked(f"{self.run_dir}: its lock file keeps being replaced; is another process "
                           f"creating and removing this directory?")

    def _take_over(self, previous: dict) -> None:
        if previous:
            print(f"{self.run_dir}: taking over the lock left by {_holder_text(previous)}, "
                  f"whose process is gone", file=sys.stderr)
        record = {"pid": os.getpid(), "host": socket.gethostname(),
                  "started": datetime.datetime.now().astimezone().isoformat(timespec="seconds")}
        data = (json.dumps(record) + "\n").encode()
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, data, 0)

    def release(self) -> None:
        """Empties the record and unlocks (the empty file stays: removing it
        would race with a process opening it)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        with contextlib.suppress(OSError):  # a full or vanished disk must not hide the error being raised
            os.ftruncate(fd, 0)
        os.close(fd)  # closing the descriptor releases the flock

    @property
    def held(self) -> bool:
        return self._fd is not None


def _read_record(fd: int) -> dict:
    try:
        text = os.pread(fd, 4096, 0).decode(errors="replace").strip()
        return json.loads(text) if text else {}
    except (OSError, ValueError):
        return {}


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except FileNotFoundError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _mount_of(path: Path, mounts: str) -> tuple[str, str, list[str]] | None:
    """(mount point, file system type, options) of the mount holding `path`,
    from the text of /proc/self/mounts (the last of equal mount points is
    the one on top)."""
    target, best = str(Path(path).resolve()), None
    for line in mounts.splitlines():
        fields = line.split()
        if len(fields) < 4:
            continue
        point = fields[1].replace("\\040", " ")  # the file's escape for a space
        inside = target == point or target.startswith(point.rstrip("/") + "/")
        if inside and (best is None or len(point) >= len(best[0])):
            best = (point, fields[2], fields[3].split(","))
    return best


def local_locks_only(path: Path, mounts: str | None = None) -> str | None:
    """The mount option (`LOCAL_LOCK_OPTIONS`) that makes locks under `path`
    local to this host: an NFS mount with it lets a process on another
    client take the same run directory. None elsewhere (Linux maps flock()
    on NFS to the server's byte-range locks, which every client sees)."""
    if mounts is None:
        try:
            mounts = MOUNTS.read_text()
        except OSError:
            return None
    found = _mount_of(path, mounts)
    if found is None or not found[1].startswith("nfs"):
        return None
    return next((o for o in LOCAL_LOCK_OPTIONS if o in found[2]), None)


def claim(runs_dir: Path, name: str, fixed: bool) -> tuple[Path, bool]:
    """The run directory for `name` under `runs_dir`: (path, created here).

    A `fixed` name (the user's run_name) is used as it is, existing or not.
    A generated one (`<env>-<date>-<time>`) two processes may both pick in
    the same second: the directory's creation decides, and the later one
    gets `-2`, `-3`, ..."""
    Path(runs_dir).mkdir(parents=True, exist_ok=True)
    for i in range(1, 1000):
        path = Path(runs_dir) / (name if i == 1 else f"{name}-{i}")
        try:
            path.mkdir(parents=fixed)
            return path, True
        except FileExistsError:
            if fixed:
                return path, False
    raise FileExistsError(f"{runs_dir}: no free run name {name}-<n>; give run_name=")


def write_atomic(path: Path, text: str | bytes) -> None:
    """`path` replaced by `text` whole: written beside it, synced, renamed over it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with with_filename(path), open(tmp, "wb" if isinstance(text, bytes) else "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def with_filename(path: Path) -> Iterator[None]:
    """OSErrors raised inside name `path` when they name no file (a failed
    flush of a buffered write names none)."""
    try:
        yield
    except OSError as e:
        if e.filename is None:
            e.filename = str(path)
        raise


_STRERRORS = {os.strerror(n): n for n in WRITE_ERRNOS}
# TensorStore's messages: `... Failed writing: "/path/...": ... No space left on device [os_error_code='28']`
_QUOTED_PATH = re.compile(r"\"(/[^\"]+)\"|'(/[^']+)'")


def disk_failure(exc: BaseException) -> tuple[int, str | None] | None:
    """(errno, path or None) if a write failed for a reason of the storage's
    (`WRITE_ERRNOS`) anywhere in `exc`'s chain of causes and contexts."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in WRITE_ERRNOS:
            return exc.errno, None if exc.filename is None else str(exc.filename)
        text = str(exc)
        for message, number in _STRERRORS.items():
            if message in text:
                match = _QUOTED_PATH.search(text)
                return number, (match.group(1) or match.group(2)) if match else None
        exc = exc.__cause__ or exc.__context__
    return None
