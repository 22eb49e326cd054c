"""All-or-nothing writes: scene files through a temporary file, other outputs (``eval --json``)
through a temporary file too, each swapped in with ``os.replace`` only once what was written
is known to be in it.

A command that writes (``cluster``, ``refine``) never opens a scene file for writing. It reads
``scene.h5`` into memory, creates ``.scene.h5.rvloss-HOST-PID-RANDOM.tmp`` in the same folder
(a shortened name with a hash where that would be longer than the file system allows) and lets
HDF5 write its new datasets into the in-memory image only. At the end it verifies the image
(every object of the original is still there with its shape and dtype; every dataset written
reads back with the checksum of what was written), writes it to the temporary file with every
error raised, fsyncs it and checks it reads back byte for byte (a full disk or a quota surfaces
here, as an error naming the scene). Only then, holding a lock on the original, it checks that
the original was not changed meanwhile (same inode, size and modification time) and renames the
temporary file over it (atomic on POSIX file systems), then fsyncs the folder. Readers therefore
see either the old file or the complete new one. Whatever stops the process before the rename
(Ctrl-C, SIGTERM, SIGKILL, a crash, a full disk) leaves the original as it was. A temporary
file left behind by a killed process is removed by the next run on that machine that works on
that scene, once the process that made it is gone; those of processes that are still running,
or that ran on another machine, are left alone.

It costs, per worker, memory for about twice the scene file being worked on and free space for
one more copy of it.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import io
import os
import secrets
import socket
import stat
import tempfile
from pathlib import Path

import numpy as np

from .layout import TEMP_MARKER


class WriteError(RuntimeError):
    """A write whose data did not reach the file (full disk, quota, I/O error) or that would
    replace something the tool did not write; nothing was replaced."""


def _why(e: BaseException) -> str:
    if isinstance(e, OSError) and e.errno:
        return e.strerror or os.strerror(e.errno)
    return str(e)


def _host() -> str:
    host = socket.gethostname().split(".")[0].replace("-", "_") or "host"
    return host[:32]


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return 255


def _prefix(path: Path) -> str:
    """``.NAME.rvloss-`` for ``path``: NAME shortened (its start and a hash of the whole
    name) where the temporary name would not fit the file system's NAME_MAX."""
    name = path.name
    room = _name_max(path.parent) - len(f"{TEMP_MARKER}{_host()}-{2**22}-{'0' * 8}.tmp") - 1
    if len(os.fsencode(name)) > room:
        digest = hashlib.sha1(os.fsencode(name)).hexdigest()[:12]
        head = os.fsencode(name)[: max(0, room - 13)].decode("utf-8", "ignore")
        name = f"{head}~{digest}"
    return f".{name}{TEMP_MARKER}"


def temp_name(path: Path) -> Path:
    return path.with_name(f"{_prefix(path)}{_host()}-{os.getpid()}-{secrets.token_hex(4)}.tmp")


def _owner(temp: Path, prefix: str) -> tuple[str, int] | None:
    """(host, pid) of the process that made a temporary copy, from its name."""
    rest = temp.name[len(prefix) : -len(".tmp")]
    try:
        host, pid, _ = rest.rsplit("-", 2)
        return host, int(pid)
    except ValueError:
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def stale_temps(path: Path) -> list[Path]:
    """Temporary copies of ``path`` left by processes of this machine that are gone (a copy
    of a live process, of one run at the same time, or of another machine is not stale)."""
    prefix = _prefix(path)
    out = []
    for p in path.parent.iterdir():
        if not (p.name.startswith(prefix) and p.name.endswith(".tmp")):
            continue
        owner = _owner(p, prefix)
        if owner is not None and owner[0] == _host() and not _alive(owner[1]):
            out.append(p)
    return sorted(out)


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


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def checksum(value: np.ndarray) -> str:
    return hashlib.blake2b(np.ascontiguousarray(value).tobytes(), digest_size=16).hexdigest()


def inventory(f) -> dict[str, tuple]:
    """{path: (kind, shape, dtype)} of every object of an open HDF5 file (metadata only)."""
    import h5py

    out: dict[str, tuple] = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            out[name] = ("dataset", obj.shape, obj.dtype.str)
        else:
            out[name] = ("group", None, None)

    f.visititems(visit)
    return out


class SceneUpdate:
    """``with SceneUpdate(path) as f:`` yields the scene opened with h5py (``r+``) on an image
    of the file in memory; ``put(group, name, value, attrs)`` writes a dataset into it (and
    remembers its checksum); ``commit()`` inside the block verifies the image, writes it to the
    temporary file and swaps that in; leaving the block without commit() (or by an exception)
    removes the temporary file and leaves ``path`` untouched. Errors of the copy, the write,
    the verification or the swap raise WriteError naming the scene.

    HDF5 writes only to memory here: once a write of HDF5 to a file fails (a full disk), h5py
    reports it only where it frees its objects, ignores it, and the process can crash when HDF5
    shuts down. Python writes the finished image, where every error is an OSError."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.temp: Path | None = None
        self.file = None
        self._buffer: io.BytesIO | None = None
        self._stamp = None
        self._mode = 0o644
        self._inventory: dict[str, tuple] = {}
        self._written: dict[str, tuple] = {}
        self.committed = False

    def _fail(self, what: str, e: BaseException) -> WriteError:
        return WriteError(f"{what} failed ({_why(e)}); {self.path} was left as it was")

    def __enter__(self):
        import h5py

        for p in stale_temps(self.path):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        with open(self.path, "rb") as src:
            st = os.fstat(src.fileno())
            self._stamp = _stamp(st)
            self._mode = stat.S_IMODE(st.st_mode)
            data = src.read()
        if len(data) != st.st_size:
            raise WriteError(f"{self.path} changed while it was read; nothing was written")
        self.temp = temp_name(self.path)
        try:
            # The temporary file is made now (empty): it marks the scene as worked on.
            os.close(os.open(self.temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, self._mode))
            self._buffer = io.BytesIO(data)
            del data
            self.file = h5py.File(self._buffer, "r+")
            self._inventory = inventory(self.file)
        except OSError as e:
            self._remove()
            raise self._fail("starting the update of the scene file", e) from e
        except BaseException:
            self._remove()
            raise
        return self.file

    def put(self, group, name: str, value: np.ndarray, attrs: dict) -> None:
        """Writes ``value`` as dataset ``name`` of ``group`` (in place when one of the same
        shape and dtype is there, so that rewriting leaves no dead space)."""
        value = np.ascontiguousarray(value)
        if name in group:
            d = group[name]
            if d.shape == value.shape and d.dtype == value.dtype:
                d[...] = value
            else:
                del group[name]
                d = group.create_dataset(name, data=value)
        else:
            d = group.create_dataset(name, data=value)
        for k, v in attrs.items():
            d.attrs[k] = v
        self._written[d.name.lstrip("/")] = (value.shape, value.dtype.str, checksum(value))

    def _verify(self, image) -> None:
        """The finished image holds every object of the original (same shape and dtype) and
        every dataset written reads back with the checksum of what was written."""
        import h5py

        with h5py.File(io.BytesIO(image), "r") as f:
            have = inventory(f)
            for name, entry in self._inventory.items():
                if name not in self._written and have.get(name) != entry:
                    raise OSError(errno.EIO, f"{name} of the scene is damaged in the update")
            for name, (shape, dtype, digest) in self._written.items():
                if name not in have:
                    raise OSError(errno.EIO, f"{name} is missing from the update")
                d = f[name]
                if d.shape != shape or d.dtype.str != dtype or checksum(d[()]) != digest:
                    raise OSError(errno.EIO, f"{name} does not read back as written")

    def _write_temp(self, image) -> None:
        """Writes the image to the temporary file, fsyncs it and checks it reads back."""
        fd = os.open(self.temp, os.O_WRONLY | os.O_TRUNC)
        try:
            view = memoryview(image)
            done = 0
            while done < len(view):
                done += os.write(fd, view[done : done + (64 << 20)])
            os.fsync(fd)
        finally:
            os.close(fd)
        if os.stat(self.temp).st_size != len(image):
            raise OSError(errno.EIO, "the temporary file is shorter than what was written")
        want = hashlib.blake2b(image, digest_size=16).digest()
        got = hashlib.blake2b(digest_size=16)
        with open(self.temp, "rb") as f:
            while chunk := f.read(16 << 20):
                got.update(chunk)
        if got.digest() != want:
            raise OSError(errno.EIO, "the temporary file does not read back as written")

    def commit(self) -> None:
        """Closes the image, verifies it, writes it to the temporary file, checks that the
        original is unchanged and swaps the temporary file in."""
        f, self.file = self.file, None
        f.close()
        image = self._buffer.getbuffer()
        try:
            self._verify(image)
            self._write_temp(image)
        except OSError as e:
            raise self._fail("writing the temporary copy", e) from e
        finally:
            del image
            self._buffer = None
        fd = os.open(self.path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)  # one swap at a time among runs on this scene
            if _stamp(os.stat(self.path)) != self._stamp:
                raise WriteError(
                    f"{self.path} was changed by someone else while this run worked "
                    "on it; nothing was written (run again)"
                )
            try:
                os.replace(self.temp, self.path)
            except OSError as e:
                raise self._fail("renaming the temporary copy over the scene file", e) from e
        finally:
            os.close(fd)
        self.temp = None
        self.committed = True
        _fsync_dir(self.path.parent)

    def _remove(self) -> None:
        if self.file is not None:
            with contextlib.suppress(Exception):  # already failing: the image goes anyway
                self.file.close()
            self.file = None
        self._buffer = None
        if self.temp is not None:
            with contextlib.suppress(FileNotFoundError):
                self.temp.unlink()
            self.temp = None

    def __exit__(self, *exc):
        self._remove()
        return False


# --- other outputs -----------------------------------------------------------------------


def _is_hdf5(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(8) == b"\x89HDF\r\n\x1a\n"
    except OSError:
        return False


def check_output(path: str | os.PathLike, option: str, inputs=()) -> Path:
    """The file an output option names, resolved through symlinks, checked before any work:
    it must be a regular file or not exist, not be one of ``inputs`` nor any HDF5 file, and
    its folder must exist and be writable. Returns the resolved path; raises ValueError
    naming ``option``."""
    p = Path(path)
    target = Path(os.path.realpath(p))
    if target.exists():
        st = os.stat(target)
        if stat.S_ISDIR(st.st_mode):
            raise ValueError(f"{option}: {path} is a folder")
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{option}: {path} is not a regular file (a device, a pipe, ...)")
        for i in inputs:
            with contextlib.suppress(OSError):
                if os.path.samefile(target, i):
                    raise ValueError(f"{option}: {path} is an input scene file")
        if _is_hdf5(target):
            raise ValueError(f"{option}: {path} is an HDF5 file; it is not replaced")
        if not os.access(target, os.W_OK):
            raise ValueError(f"{option}: {path} is not writable")
    folder = target.parent
    if not folder.is_dir():
        raise ValueError(f"{option}: the folder of {path} does not exist")
    try:
        fd, probe = tempfile.mkstemp(prefix=".rvloss-", suffix=".tmp", dir=folder)
    except OSError as e:
        raise ValueError(f"{option}: cannot write in {folder}: {_why(e)}") from e
    os.close(fd)
    os.unlink(probe)
    return target


def write_text(path: str | os.PathLike, text: str) -> None:
    """Writes ``text`` to ``path`` (through a symlink to its target) all or nothing: a
    temporary file in the same folder, written, fsynced and checked for its size, renamed over
    the target. A new file gets the mode 0666 less the umask, an existing one keeps its
    mode. Raises WriteError (nothing replaced) on any error."""
    target = Path(os.path.realpath(path))
    data = text.encode()
    try:
        mode = stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd, tmp = tempfile.mkstemp(prefix=".rvloss-", suffix=".tmp", dir=target.parent)
    try:
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, mode)
            if os.stat(tmp).st_size != len(data):
                raise OSError(errno.EIO, "short write")
            os.replace(tmp, target)
        except OSError as e:
            raise WriteError(f"writing {path} failed ({_why(e)}); it was left as it was") from e
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(target.parent)
