"""All-or-nothing updates of scene files: work on a temporary copy, swap it in at the end.

A command that writes (``cluster``, ``refine``) never opens a scene file for writing. It copies
``scene.h5`` to ``.scene.h5.rvloss-HOST-PID-RANDOM.tmp`` in the same folder, writes its new
datasets into the copy, flushes and fsyncs it, checks that the original was not changed
meanwhile (same inode, size and modification time), and renames the copy over the original
(``os.replace``, atomic on POSIX file systems), then fsyncs the folder. Readers therefore see
either the old file or the complete new one. Whatever stops the process before the rename
(Ctrl-C, SIGTERM, SIGKILL, a crash, a full disk) leaves the original as it was; a copy left
behind by SIGKILL is removed by the next run that works on that scene. HDF5 files opened for
writing and killed mid-way can be left unreadable, which is why the original is never the one
written.

It costs one copy of the scene file per run that changes it and, while a scene is worked on,
free space for one more copy of it per worker.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import socket
from pathlib import Path

from .layout import TEMP_MARKER


def temp_name(path: Path) -> Path:
    host = socket.gethostname().split(".")[0].replace("-", "_") or "host"
    return path.with_name(
        f".{path.name}{TEMP_MARKER}{host}-{os.getpid()}-{secrets.token_hex(4)}.tmp"
    )


def stale_temps(path: Path) -> list[Path]:
    """Temporary copies of ``path`` left by earlier, interrupted runs."""
    prefix = f".{path.name}{TEMP_MARKER}"
    return sorted(
        p for p in path.parent.iterdir() if p.name.startswith(prefix) and p.name.endswith(".tmp")
    )


def _stamp(st: os.stat_result) -> tuple[int, int, int]:
    return (st.st_ino, st.st_size, st.st_mtime_ns)


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class SceneUpdate:
    """``with SceneUpdate(path) as f:`` yields the temporary copy opened with h5py (``r+``);
    ``commit()`` inside the block swaps it in; leaving the block without commit() (or by an
    exception) removes the copy and leaves ``path`` untouched."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.temp: Path | None = None
        self.file = None
        self._stamp = None
        self.committed = False

    def __enter__(self):
        import h5py

        for p in stale_temps(self.path):
            try:
                p.unlink()
            except FileNotFoundError:
                pass
        self._stamp = _stamp(os.stat(self.path))
        self.temp = temp_name(self.path)
        try:
            shutil.copyfile(self.path, self.temp)
            shutil.copymode(self.path, self.temp)
            self.file = h5py.File(self.temp, "r+")
        except BaseException:
            self._remove()
            raise
        return self.file

    def commit(self) -> None:
        """Flushes the copy, checks the original is unchanged and swaps the copy in."""
        self.file.flush()
        self.file.close()
        self.file = None
        fd = os.open(self.temp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        if _stamp(os.stat(self.path)) != self._stamp:
            raise RuntimeError(
                f"{self.path} was changed by someone else while this run worked "
                "on it; nothing was written (run again)"
            )
        os.replace(self.temp, self.path)
        self.temp = None
        self.committed = True
        _fsync_dir(self.path.parent)

    def _remove(self) -> None:
        if self.file is not None:
            with contextlib.suppress(Exception):  # already failing: the copy goes anyway
                self.file.close()
            self.file = None
        if self.temp is not None:
            try:
                self.temp.unlink()
            except FileNotFoundError:
                pass
            self.temp = None

    def __exit__(self, *exc):
        self._remove()
        return False
