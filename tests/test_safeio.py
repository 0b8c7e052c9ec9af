"""Locks, atomic writes and orphaned temporaries (mpr.safeio)."""

from __future__ import annotations

import errno
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mpr import safeio
from mpr.errors import MprError
from mpr.safeio import DiskFull, LockTimeout, file_lock, remove_orphans, temporary_path


def test_a_lock_held_elsewhere_is_waited_for_then_given_up_naming_the_holder(
    tmp_path: Path,
) -> None:
    lock = tmp_path / "x.lock"
    said: list[str] = []
    with file_lock(lock, "the thing"):
        with pytest.raises(LockTimeout) as info, file_lock(
            lock, "the thing", timeout=0.2, notify=said.append
        ):
            pass
        with pytest.raises(LockTimeout), file_lock(lock, "the thing", shared=True, timeout=0):
            pass  # no shared lock beside an exclusive one
    assert f"pid {os.getpid()} on {safeio.host()}" in str(info.value)
    assert said and said[0].startswith(f"waiting for pid {os.getpid()}")
    with file_lock(lock, "a", shared=True), file_lock(lock, "b", shared=True, timeout=0):
        pass  # shared holders coexist


def test_a_holder_that_has_not_yet_said_who_it_is_is_named_once_it_has(
    tmp_path: Path,
) -> None:
    import fcntl
    import threading

    lock = tmp_path / "x.lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)  # held, but who holds it is not written yet
    said: list[str] = []

    def introduce_then_release() -> None:
        time.sleep(0.2)
        os.pwrite(fd, b'{"pid": 4242, "host": "h", "since": 0}', 0)
        time.sleep(0.3)
        fcntl.flock(fd, fcntl.LOCK_UN)

    worker = threading.Thread(target=introduce_then_release)
    worker.start()
    with file_lock(lock, "the thing", timeout=10, notify=said.append):
        pass
    worker.join()
    os.close(fd)
    assert len(said) == 1 and said[0].startswith("waiting for pid 4242 on h")
    fd = os.open(lock, os.O_RDWR)
    os.ftruncate(fd, 0)
    fcntl.flock(fd, fcntl.LOCK_EX)  # a holder that never says who it is
    said.clear()
    with (
        pytest.raises(LockTimeout, match="in use by another process"),
        file_lock(lock, "the thing", timeout=1.5, notify=said.append),
    ):
        pass
    os.close(fd)
    assert said and said[0].startswith("waiting for another process")


def test_the_lock_timeout_comes_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(safeio.TIMEOUT_ENV, raising=False)
    assert safeio.lock_timeout(5.0) == 5.0
    monkeypatch.setenv(safeio.TIMEOUT_ENV, "0.5")
    assert safeio.lock_timeout(None) == 0.5
    monkeypatch.setenv(safeio.TIMEOUT_ENV, "none")
    assert safeio.lock_timeout(5.0) is None
    monkeypatch.setenv(safeio.TIMEOUT_ENV, "soon")
    with pytest.raises(MprError, match="MPR_LOCK_TIMEOUT='soon'"):
        safeio.lock_timeout(5.0)


def test_only_temporaries_of_dead_processes_on_this_host_are_removed(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
    mine = temporary_path(tmp_path / "last.pt")
    orphan = tmp_path / f".last.pt.{safeio.host()}.{dead}.0123abcd.tmp"
    remote = tmp_path / f".last.pt.elsewhere.{dead}.0123abcd.tmp"
    legacy = tmp_path / ".last.pt.k3j2l1x9.tmp"  # an older mpr's mkstemp name
    for p in (mine, orphan, remote, legacy, tmp_path / "last.pt"):
        p.write_bytes(b"x")
    assert remove_orphans(tmp_path) == [orphan]
    os.utime(legacy, (0, 0))
    assert remove_orphans(tmp_path) == [legacy]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [mine.name, remote.name, "last.pt"]
    )


def test_disk_full_is_an_mpr_error_and_an_os_error_that_pickles() -> None:
    exc = DiskFull("/data/x.npy", needed=2_500_000, free=1000)
    assert isinstance(exc, MprError) and isinstance(exc, OSError) and exc.errno == errno.ENOSPC
    assert str(exc).startswith("/data/x.npy: no space left on device (needs 2.5 MB, 1.0 KB free)")
    again = pickle.loads(pickle.dumps(exc))
    assert (again.filename, again.needed, again.free, str(again)) == (
        exc.filename, exc.needed, exc.free, str(exc)
    )  # fmt: skip


def test_an_interrupted_atomic_write_keeps_the_old_file(tmp_path: Path) -> None:
    path = safeio.atomic_write_text(tmp_path / "a.json", "old")

    def dies(fh: object) -> None:
        fh.write(b"half")  # type: ignore[attr-defined]
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        safeio.atomic_write(path, dies)
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.json"]

    def fails(fh: object) -> None:
        raise OSError(errno.EIO, "Input/output error")

    with pytest.raises(OSError) as info:
        safeio.atomic_write(path, fails)
    assert info.value.errno == errno.EIO and info.value.filename == str(path)
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.json"]
