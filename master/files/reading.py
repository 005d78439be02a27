"""The one safe reader: regular files only (a FIFO never blocks), the size bounded before reading, a UTF-8
byte-order mark tolerated (re-exported by :mod:`vrtcosim.files`)."""
from __future__ import annotations

import contextlib
import os
import stat
from pathlib import Path

from vrtcosim.errors import VrtcosimError

MiB = 1 << 20


class InputError(VrtcosimError, OSError, ValueError):
    """An input that cannot be read safely (not a regular file, too large, unreadable, not text)."""


def file_kind(mode: int) -> str:
    """How a file that is not a regular one is named in a message ('a FIFO', 'a folder', ...)."""
    for test, word in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return word
    return "not a regular file"


#: the default bound on a file read whole (an FMU, an SSP, a parameter set, a load-cell record)
DEFAULT_MAX_BYTES = 4096 * MiB


@contextlib.contextmanager
def open_input(path, what: str = "input", max_bytes: int = DEFAULT_MAX_BYTES, error: type = None):
    """A binary file object for a regular file at most ``max_bytes`` long; anything else one clear error.

    Opened non-blocking first (a FIFO never hangs), checked with ``fstat`` on the opened file (no race
    between the check and the read), then switched back to blocking.  ``error``: the exception raised
    (default :class:`InputError`).
    """
    path = Path(path)
    if error is not None and error is not InputError:
        try:
            with open_input(path, what, max_bytes) as f:
                yield f
        except InputError as e:
            raise error(str(e)) from None
        return
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except IsADirectoryError:
        raise InputError(f"{what} {str(path)!r} is a folder, not a file") from None
    except FileNotFoundError:
        raise InputError(f"{what} {str(path)!r} does not exist") from None
    except OSError as e:
        raise InputError(f"{what} {str(path)!r} cannot be opened: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{what} {str(path)!r} is {file_kind(st.st_mode)}, not a regular file")
        if st.st_size > max_bytes:
            raise InputError(f"{what} {str(path)!r} is {st.st_size} bytes, more than the limit {max_bytes}")
        os.set_blocking(fd, True)
        f = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    with f:
        yield _Bounded(f, max_bytes, path, what)


class _Bounded:
    """A read-only file that refuses to return more than ``limit`` bytes (a file growing while read)."""

    def __init__(self, f, limit: int, path: Path, what: str):
        self.f, self.limit, self.n, self.path, self.what = f, limit, 0, path, what

    def read(self, n: int = -1) -> bytes:
        want = self.limit + 1 - self.n if n is None or n < 0 else min(n, self.limit + 1 - self.n)
        data = self.f.read(max(want, 0)) if want > 0 else b""
        self.n += len(data)
        if self.n > self.limit:
            raise InputError(f"{self.what} {str(self.path)!r} grew past the limit {self.limit} bytes while read")
        return data

    def __getattr__(self, k):
        return getattr(self.f, k)


def read_input(path, what: str = "input", max_bytes: int = DEFAULT_MAX_BYTES, error: type = None) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (see :func:`open_input`)."""
    try:
        with open_input(path, what, max_bytes) as f:
            try:
                return f.read()
            except OSError as e:
                if isinstance(e, InputError):
                    raise
                raise InputError(f"{what} {str(path)!r} cannot be read: {e.strerror or e}") from None
    except InputError as e:
        if error is None or error is InputError:
            raise
        raise error(str(e)) from None


def read_text(path, what: str = "input", max_bytes: int = 256 * MiB, error: type = None) -> str:
    """A UTF-8 text file (a leading byte-order mark, as Excel's "CSV UTF-8" writes, is dropped)."""
    data = read_input(path, what, max_bytes, error)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise (error or InputError)(f"{what} {str(path)!r} is not UTF-8 text (byte {e.start})") from None


def check_input(path, what: str = "input", max_bytes: int = DEFAULT_MAX_BYTES, error: type = None) -> Path:
    """Refuse a path that is not a regular file of at most ``max_bytes`` before a library opens it by name."""
    with open_input(path, what, max_bytes, error):
        pass
    return Path(path)
