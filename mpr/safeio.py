"""Crash- and concurrency-safe files: advisory locks, atomic writes, disk-full errors.

Used by the prepared cache, checkpoints and the MLflow store. A lock is an ``fcntl.flock`` on
a small lock file; the kernel drops it when its holder dies, so a ``kill -9`` never leaves a
stale lock. An exclusive holder writes its pid, host and purpose into the lock file, so a
process that has to wait can say for whom.

How long to wait for a lock: the caller's default, or ``$MPR_LOCK_TIMEOUT`` seconds when set
(``0``: give up at once; empty or ``none``: wait for as long as it takes).

Atomic writes go to a temporary file in the target's folder, named
``.<name>.<host>.<pid>.<random>.tmp``, that is fsynced and renamed over the target. On any
failure the temporary is removed and the previous file is left as it was; a temporary left by
a killed process is recognised by its dead pid (:func:`remove_orphans`).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import secrets
import socket
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from .errors import MprError

try:  # POSIX; elsewhere locks are not taken (single-process use only)
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

TIMEOUT_ENV = "MPR_LOCK_TIMEOUT"
#: errnos that mean "the disk (or the quota) is full".
FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})
TMP_SUFFIX = ".tmp"


def host() -> str:
    return socket.gethostname()


def pid_alive(pid: int) -> bool:
    """Is a process with this pid running on this host?"""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, owned by someone else
        return True
    return True


def process_started(pid: int) -> str | None:
    """The start time of process ``pid`` in clock ticks since boot (Linux), else None.

    With the pid it identifies a process even after the pid is reused."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[-1].split()
    return fields[19] if len(fields) > 19 else None


def human_bytes(n: int) -> str:
    value = float(n)
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if value < 1000 or unit == "TB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1000
    raise AssertionError("unreachable")


def free_bytes(path: str | Path) -> int | None:
    """Bytes available to this user on the file system holding ``path`` (or its parents)."""
    p = Path(path).absolute()
    for folder in (p, *p.parents):
        try:
            st = os.statvfs(folder)
        except OSError:
            continue
        return int(st.f_bavail) * int(st.f_frsize)
    return None


# ---- errors ------------------------------------------------------------------------------


class DiskFull(MprError, OSError):
    """No space left (or quota exceeded) while writing ``filename``; ``needed`` and ``free``
    are bytes (None when not known). Both an ``MprError`` and an ``OSError`` (ENOSPC)."""

    def __init__(
        self,
        path: str | Path,
        needed: int | None = None,
        free: int | None = None,
        code: int = errno.ENOSPC,
    ) -> None:
        OSError.__init__(self, code, os.strerror(code), str(path))
        self.needed = needed
        self.free = free

    def __reduce__(self) -> tuple[Any, ...]:  # pickles across worker processes
        return (type(self), (self.filename, self.needed, self.free, self.errno))

    def __str__(self) -> str:
        what = "no space left on device" if self.errno == errno.ENOSPC else "disk quota exceeded"
        amounts = []
        if self.needed is not None:
            amounts.append(f"needs {human_bytes(self.needed)}")
        if self.free is not None:
            amounts.append(f"{human_bytes(self.free)} free")
        extra = f" ({', '.join(amounts)})" if amounts else ""
        return f"{self.filename}: {what}{extra}; free some space and run the command again"


def with_path(exc: OSError, path: str | Path, needed: int | None = None) -> OSError:
    """``exc`` naming ``path``: a :class:`DiskFull` for a full disk, else the same kind of
    ``OSError`` with its filename set."""
    if isinstance(exc, DiskFull):
        return exc
    if exc.errno in FULL_ERRNOS:
        return DiskFull(path, needed, free_bytes(path), exc.errno)
    if exc.errno is None or exc.filename == str(path):
        return exc
    return OSError(exc.errno, exc.strerror, str(path))


def check_free_space(path: str | Path, needed: int) -> None:
    """Raise :class:`DiskFull` now when writing ``needed`` bytes at ``path`` cannot fit."""
    free = free_bytes(path)
    if free is not None and needed > free:
        raise DiskFull(path, needed, free)


# ---- locks -------------------------------------------------------------------------------


class LockTimeout(MprError):
    """Another process held a lock for longer than we were willing to wait."""


def lock_timeout(default: float | None) -> float | None:
    """``$MPR_LOCK_TIMEOUT`` seconds when set (``none``: no limit), else ``default``."""
    raw = os.environ.get(TIMEOUT_ENV, "").strip().lower()
    if not raw:
        return default
    if raw in ("none", "inf", "infinite"):
        return None
    try:
        return max(0.0, float(raw))
    except ValueError:
        raise MprError(
            f"${TIMEOUT_ENV}={raw!r}: expected seconds (a number) or 'none'"
        ) from None


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


_UNKNOWN_HOLDER = "another process"


def _holder(fd: int) -> str:
    try:
        doc = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
    except (OSError, ValueError, UnicodeDecodeError):
        doc = {}
    if not isinstance(doc, dict) or "pid" not in doc:
        return _UNKNOWN_HOLDER
    since = time.strftime("%H:%M:%S", time.localtime(float(doc.get("since", 0))))
    return f"pid {doc['pid']} on {doc.get('host', '?')} (since {since})"


@contextlib.contextmanager
def file_lock(
    path: str | Path,
    purpose: str,
    *,
    shared: bool = False,
    timeout: float | None = None,
    notify: Callable[[str], None] | None = None,
    required: bool = True,
) -> Iterator[None]:
    """Hold an exclusive (or ``shared``) lock on ``path`` while the block runs.

    When another process holds it, ``notify`` (default: a line on stderr) is told once who,
    and the lock is retried until ``timeout`` seconds have passed (None: no limit); then
    :class:`LockTimeout` names the lock file and its holder. ``required=False`` runs the
    block without a lock when the lock file cannot be created (a read-only folder).
    """
    path = Path(path)
    if fcntl is None:  # pragma: no cover
        yield
        return
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as exc:
        if not required and exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            yield
            return
        raise with_path(exc, path) from exc
    mode = fcntl.LOCK_SH if shared else fcntl.LOCK_EX
    try:
        start = time.monotonic()
        told = False
        delay = 0.05
        while True:
            try:
                fcntl.flock(fd, mode | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                waited = time.monotonic() - start
                if timeout is not None and waited >= timeout:
                    raise LockTimeout(
                        f"{path}: {purpose} is in use by {_holder(fd)}; gave up after "
                        f"{waited:.0f} s (wait longer with ${TIMEOUT_ENV}=SECONDS or 'none')"
                    ) from None
                holder = "" if told else _holder(fd)
                # the holder writes who it is just after it takes the lock: give it a moment
                if holder and (holder != _UNKNOWN_HOLDER or waited >= 1.0):
                    limit = "" if timeout is None else f" (up to {timeout:g} s)"
                    (notify or _stderr)(
                        f"waiting for {holder}, which is using {purpose}{limit}; lock {path}"
                    )
                    told = True
                time.sleep(delay)
                delay = min(0.5, delay * 1.5)
        if not shared:
            info = {"pid": os.getpid(), "host": host(), "since": time.time(), "purpose": purpose}
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
                os.pwrite(fd, json.dumps(info).encode(), 0)
        try:
            yield
        finally:
            if not shared:
                with contextlib.suppress(OSError):
                    os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


# ---- atomic writes and their temporaries -------------------------------------------------


def temporary_path(path: str | Path) -> Path:
    """A fresh temporary name next to ``path`` that says which process wrote it."""
    path = Path(path)
    token = secrets.token_hex(4)
    return path.with_name(f".{path.name}.{host()}.{os.getpid()}.{token}{TMP_SUFFIX}")


def _temporary_owner(name: str) -> tuple[bool, int] | None:
    """(written on this host?, pid) of a :func:`temporary_path` name, else None."""
    parts = name[1 : -len(TMP_SUFFIX)].rsplit(".", 2)  # "<target>.<host>", pid, token
    if len(parts) != 3 or not parts[1].isdigit() or not re.fullmatch(r"[0-9a-f]{8}", parts[2]):
        return None
    return parts[0].endswith(f".{host()}"), int(parts[1])


def remove_orphans(folder: str | Path, legacy_age_s: float = 3600.0) -> list[Path]:
    """Delete temporaries in ``folder`` whose writer is gone; returns what was removed.

    A temporary named by :func:`temporary_path` is orphaned when its pid is not running on
    this host (another host's temporaries are left alone). Any other ``.<name>.*.tmp`` (older
    mpr versions) counts as orphaned once older than ``legacy_age_s``."""
    folder = Path(folder)
    removed: list[Path] = []
    try:
        candidates = [p for p in folder.iterdir() if p.name.startswith(".")]
    except OSError:
        return removed
    for p in candidates:
        if not p.name.endswith(TMP_SUFFIX) or not p.is_file():
            continue
        owner = _temporary_owner(p.name)
        if owner is not None:
            here, pid = owner
            orphan = here and pid != os.getpid() and not pid_alive(pid)
        else:
            try:
                orphan = time.time() - p.stat().st_mtime > legacy_age_s
            except OSError:
                continue
        if orphan:
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
    return removed


class _RecordingWriter:
    """A binary file wrapper that remembers the first ``OSError`` of a write (torch.save
    reports a failed write as a vague RuntimeError) and counts the bytes written."""

    def __init__(self, fh: IO[bytes]) -> None:
        self.fh = fh
        self.error: OSError | None = None
        self.written = 0

    def write(self, data: Any) -> int:
        try:
            n = self.fh.write(data)
        except OSError as exc:
            self.error = self.error or exc
            raise
        self.written += int(n or 0)
        return int(n or 0)

    def flush(self) -> None:
        try:
            self.fh.flush()
        except OSError as exc:
            self.error = self.error or exc
            raise


def fsync_dir(folder: str | Path) -> None:
    with contextlib.suppress(OSError):  # not every platform can open a directory
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write(
    path: str | Path,
    write: Callable[[Any], None],
    *,
    needed: Callable[[], int | None] | None = None,
    durable: bool = True,
) -> Path:
    """Write ``path`` through ``write(fh)`` atomically (permissions from the umask: 0644).

    On any failure the temporary file is removed and ``path`` keeps its previous content; an
    ``OSError`` (also one hidden behind another exception by ``write``) is raised naming
    ``path``, a full disk as :class:`DiskFull` with ``needed()`` bytes when known. With
    ``durable`` the file and its folder are fsync'ed; without it (a cache that can be made
    again) readers still never see half a file, but a power cut may lose it."""
    path = Path(path)
    tmp = temporary_path(path)
    recorder: _RecordingWriter | None = None
    try:
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            with os.fdopen(fd, "wb") as fh:
                recorder = _RecordingWriter(fh)
                write(recorder)
                fh.flush()
                if durable:
                    os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException as exc:
            tmp.unlink(missing_ok=True)
            cause = exc if isinstance(exc, OSError) else recorder.error if recorder else None
            if cause is None or isinstance(exc, KeyboardInterrupt):
                raise
            amount = needed() if needed is not None and cause.errno in FULL_ERRNOS else None
            named = with_path(cause, path, amount)
            if named is exc:
                raise
            raise named from exc
    finally:
        tmp.unlink(missing_ok=True)
    if durable:
        fsync_dir(path.parent)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write a text file atomically (see :func:`atomic_write`)."""
    data = text.encode("utf-8")
    return atomic_write(path, lambda fh: fh.write(data), needed=lambda: len(data))
