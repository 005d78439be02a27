"""The safe writer: output checks, whole files replaced at the end, streamed rows, locked and transactional
output folders (the package's docstring and docs/security.md say what each guarantees)."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import functools
import hashlib
import inspect
import json
import os
import secrets
import stat
import threading
import time
from pathlib import Path
from typing import Any, Dict, Iterable, Iterator, List, Optional

from vrtcosim.errors import VrtcosimError
from vrtcosim.files.reading import (
    MiB,
    file_kind,
    open_input,
)

#: the journal that marks a folder whose command has not finished writing it
JOURNAL = "vrtcosim-incomplete.json"
#: the manifest a command writes last into its output folder
MANIFEST = "vrtcosim-manifest.json"
#: at most this many files of a folder input are compared with an output (a huge tree is not walked)
MAX_INPUT_FILES = 20_000


class OutputError(VrtcosimError, OSError, ValueError):
    """An output that cannot be written safely (locked, an input, a symlink, a device, a write error)."""


# --------------------------------------------------------------------------- outputs: checks


def input_files(inputs: Iterable) -> List[Path]:
    """The files ``inputs`` stand for: a file itself, a folder every regular file under it (bounded walk)."""
    out: List[Path] = []
    for i in inputs:
        if i is None:
            continue
        p = Path(i)
        if p.is_dir():
            n = 0
            for root, dirs, names in os.walk(p):
                for nm in names:
                    out.append(Path(root) / nm)
                    n += 1
                if n > MAX_INPUT_FILES:
                    break
        else:
            out.append(p)
    return out


def _same(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    try:
        return a.resolve() == b.resolve()
    except (OSError, RuntimeError):
        return os.path.abspath(a) == os.path.abspath(b)


def check_output(path, inputs: Iterable = (), what: str = "--out", outputs: Iterable = ()) -> Path:
    """Refuse an output path that is a symlink, an existing non-regular file, an input or another output.

    ``inputs``: every file (or folder: every file in it) the command reads; ``outputs``: the other files
    the same command writes (a CSV's sidecar, a report beside an ``.ssv``), each as ``(path, what)`` or a path.
    """
    path = Path(path)
    if path.is_symlink():
        raise OutputError(f"{what} {str(path)!r} is a symbolic link; refusing to write through it")
    owner = _owner(path)
    if owner is not None:  # inside a command's output folder: no symlink between the folder and the file
        _check_inside(owner[0], owner[1][:-1], path, what)
    if path.exists():
        mode = path.stat().st_mode
        if not stat.S_ISREG(mode):
            raise OutputError(f"{what} {str(path)!r} exists and is not a regular file ({file_kind(mode)}); "
                              f"refusing to replace it")
    inputs = list(inputs)
    for i in input_files(inputs):
        if _same(path, i):
            given = next((str(x) for x in inputs if x is not None and (Path(x) == i or Path(x) in i.parents)), str(i))
            extra = "" if given == str(i) else f" (in {given!r})"
            raise OutputError(f"{what} {str(path)!r} is an input of this run ({str(i)!r}{extra}); "
                              f"refusing to overwrite it")
    for o in outputs:
        o, owhat = (o if isinstance(o, tuple) else (o, "another output"))
        if o is not None and _same(path, Path(o)):
            raise OutputError(f"{what} {str(path)!r} is also {owhat} of this command ({str(o)!r}); "
                              f"refusing to write one file twice")
    return path


# --------------------------------------------------------------------------- outputs: whole files

_tx_lock = threading.Lock()
_transactions: Dict[Path, "_Transaction"] = {}


def _owner(path) -> Optional[tuple]:
    """``(transaction, parts)``: the transaction of the output folder holding ``path`` and the path's parts
    below that folder (as the path names them: through the folder's name or its real path), else None."""
    with _tx_lock:
        txs = list(_transactions.values())
    if not txs:
        return None
    a = Path(os.path.abspath(path))
    for tx in txs:
        for base in (tx.named, tx.root):
            if base in a.parents:
                return tx, a.relative_to(base).parts
    with contextlib.suppress(OSError, ValueError):  # reached through another name of the folder
        real = Path(os.path.realpath(a.parent))
        for tx in txs:
            if tx.root == real or tx.root in real.parents:
                return tx, real.relative_to(tx.root).parts + (a.name,)
    return None


def _check_inside(tx: "_Transaction", parts, path: Path, what: str) -> None:
    """Refuse a symbolic link (or a non-folder) among the folders ``parts`` below ``tx``'s output folder."""
    cur = tx.named
    for part in parts:
        cur = cur / part
        try:
            mode = os.lstat(cur).st_mode
        except FileNotFoundError:
            return  # created below, through folder descriptors that follow no link
        except OSError:
            return
        if stat.S_ISLNK(mode):
            raise OutputError(f"{what} {str(path)!r}: {str(cur)!r} is a symbolic link inside the output folder "
                              f"{str(tx.named)!r}; refusing to write through it")
        if not stat.S_ISDIR(mode):
            raise OutputError(f"{what} {str(path)!r}: {str(cur)!r} is not a folder ({file_kind(mode)})")


_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC


def _open_below(fd: int, part: str, create: bool, path: Path, what: str, tx: "_Transaction", shown: Path) -> int:
    """The folder ``part`` of the folder ``fd`` (created if ``create``), opened without following a link."""
    for attempt in (0, 1):
        try:
            return os.open(part, _DIR_FLAGS | os.O_NOFOLLOW, dir_fd=fd)
        except FileNotFoundError:
            if not create or attempt:
                raise
            with contextlib.suppress(FileExistsError):
                os.mkdir(part, 0o777, dir_fd=fd)
        except OSError as e:
            if e.errno in (errno.ELOOP, errno.ENOTDIR):
                raise OutputError(f"{what} {str(path)!r}: {str(shown)!r} is a symbolic link or not a folder inside "
                                  f"the output folder {str(tx.named)!r}; refusing to write through it") from None
            raise
    raise AssertionError("unreachable")  # pragma: no cover


@contextlib.contextmanager
def _folder_fd(path: Path, what: str, whole: bool = False) -> Iterator[int]:
    """A descriptor of the folder holding ``path`` (``whole``: of ``path`` itself), created if missing.

    Inside a command's output folder it is reached from the folder's own descriptor one part at a time
    with ``O_NOFOLLOW``, so a symlink planted there (or swapped in meanwhile) is never followed; elsewhere
    the folders the user named are followed (``results -> /scratch/results`` is the user's own layout).
    """
    path = Path(path)
    owner = _owner(path)
    parts = None if owner is None else (owner[1] if whole else owner[1][:-1])
    if owner is None or owner[0].fd is None:
        folder = path if whole else (path.parent if str(path.parent) else Path("."))
        if folder.exists() and not folder.is_dir():
            raise OutputError(f"{what} {str(path)!r}: {str(folder)!r} is not a folder ({file_kind(folder.stat().st_mode)})")
        _mkdirs(folder, what)
        fd = os.open(folder, _DIR_FLAGS)
    else:
        tx = owner[0]
        fd = os.dup(tx.fd)
        shown = tx.named
        try:
            for part in parts:
                shown = shown / part
                nfd = _open_below(fd, part, True, path, what, tx, shown)
                os.close(fd)
                fd = nfd
        except BaseException:
            os.close(fd)
            raise
    try:
        yield fd
    finally:
        os.close(fd)


def _temp_in(dfd: int, name: str) -> tuple:
    """``(fd, temporary name)``: a new file beside ``name`` in the folder ``dfd`` (O_EXCL, unpredictable)."""
    for _ in range(100):
        tmp = f".{name}.{secrets.token_hex(4)}.part"
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600,
                           dir_fd=dfd), tmp
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary name")  # pragma: no cover


def _replaceable(dfd: int, name: str, path: Path, what: str) -> None:
    """Refuse to rename over ``name`` if a symlink or a non-regular file was planted there meanwhile."""
    try:
        mode = os.stat(name, dir_fd=dfd, follow_symlinks=False).st_mode
    except FileNotFoundError:
        return
    if not stat.S_ISREG(mode):
        raise OutputError(f"{what} {str(path)!r} became a symbolic link or a non-regular file while it was "
                          f"written; refusing to replace it")


def make_folder(path, what: str = "output folder") -> Path:
    """The folder ``path``, created if missing: one clear error if it is not a folder.

    Inside a command's output folder no symlink is followed on the way to it nor at it (a planted
    ``results/transient -> ~/x`` is refused); a folder the user named may be a symlink to a folder.
    """
    path = Path(path)
    owner = _owner(path)
    if owner is not None:
        _check_inside(owner[0], owner[1], path, what)
        with _folder_fd(path, what, whole=True):
            return path
    if path.is_symlink():
        if not path.is_dir():
            raise OutputError(f"{what} {str(path)!r} is a symbolic link to {os.path.realpath(path)!r}, not to a "
                              f"folder")
        return path
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what} {str(path)!r} exists and is not a folder ({file_kind(path.stat().st_mode)})")
    _mkdirs(path, what)
    return path


def _mkdirs(path: Path, what: str) -> None:
    """``mkdir -p`` (the user's folders followed); a failure is one line naming the folder."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"{what} {str(path)!r} cannot be created: {e.strerror or e}") from None


def _transaction_inputs(path: Path) -> List[Path]:
    """The inputs declared by the transaction of the folder holding ``path`` (never written, never removed)."""
    owner = _owner(path)
    return [] if owner is None else list(owner[0].inputs)


def _note_written(path: Path) -> None:
    """Tell the transaction of the folder holding ``path`` (if any) that this run wrote it."""
    owner = _owner(path)
    if owner is not None:
        owner[0].note("/".join(owner[1]))


@contextlib.contextmanager
def replace_at_end(path, mode: str = "wb", inputs: Iterable = (), what: str = "--out", outputs: Iterable = (),
                   encoding: Optional[str] = None, newline: Optional[str] = None) -> Iterator[Any]:
    """A file object for ``path`` that replaces it only when the block succeeds (a new file + rename)."""
    path = check_output(path, list(inputs) + _transaction_inputs(path), what, outputs)
    with _folder_fd(path, what) as dfd:
        fd, tmp = _temp_in(dfd, path.name)
        try:
            kw = {} if "b" in mode else {"encoding": encoding or "utf-8", "newline": newline}
            with os.fdopen(fd, mode, **kw) as f:
                yield f
                f.flush()
                os.fchmod(f.fileno(), 0o644 & ~_umask())
                os.fsync(f.fileno())
            _replaceable(dfd, path.name, path, what)  # planted while we wrote
            os.replace(tmp, path.name, src_dir_fd=dfd, dst_dir_fd=dfd)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp, dir_fd=dfd)
            raise
    _note_written(path)


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def write_bytes(path, data: bytes, inputs: Iterable = (), what: str = "output", outputs: Iterable = ()) -> Path:
    """``data`` to ``path`` through :func:`replace_at_end`; a write error names the file."""
    path = Path(path)
    try:
        with replace_at_end(path, "wb", inputs, what, outputs) as f:
            f.write(data)
    except OutputError:
        raise
    except OSError as e:
        raise OutputError(f"cannot write {what} {str(path)!r}: {e.strerror or e}") from None
    return path


def write_text(path, text: str, inputs: Iterable = (), what: str = "output", outputs: Iterable = ()) -> Path:
    return write_bytes(path, text.encode("utf-8"), inputs, what, outputs)


def write_json(path, data: Any, inputs: Iterable = (), what: str = "output", outputs: Iterable = (), **kw) -> Path:
    kw.setdefault("indent", 2)
    return write_text(path, json.dumps(data, **kw) + "\n", inputs, what, outputs)


# --------------------------------------------------------------------------- outputs: streamed rows


class StreamFile:
    """A file written as a command goes, in whole rows, under an exclusive non-blocking ``flock``.

    :meth:`write_rows` writes a block of complete lines; if the write fails part-way (a full disk, a
    quota, an I/O error) the file is cut back to the end of the last block written whole, so the file
    always ends on a whole row, and :attr:`rows` counts the rows on disk.
    """

    def __init__(self, path, what: str = "--out", holder=None):
        self.path = check_output(path, what=what)
        self.what = what
        try:
            with _folder_fd(self.path, what) as dfd:
                fd = os.open(self.path.name, os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC,
                             0o644, dir_fd=dfd)
        except OutputError:
            raise
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise OutputError(f"{what} {str(self.path)!r} is a symbolic link; refusing to write through it") from None
            raise OutputError(f"cannot open {what} {str(self.path)!r}: {e.strerror or e}") from None
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            os.close(fd)
            raise OutputError(f"{what} {str(self.path)!r} exists and is not a regular file ({file_kind(mode)}); "
                              f"refusing to replace it")
        _flock(fd, self.path, holder)
        os.set_blocking(fd, True)
        os.ftruncate(fd, 0)
        self.fd = fd
        self.size = 0   #: bytes on disk, always the end of a whole row
        self.rows = 0   #: rows on disk (lines written by write_rows)

    def _error(self, e: OSError) -> OutputError:
        err = OutputError(f"cannot write {str(self.path)!r}: {e.strerror or e}")
        err.errno = e.errno
        return err

    def write_rows(self, lines: List[str], count: bool = True) -> None:
        """Write complete lines (each without its newline); all of them or, on an error, none."""
        if not lines or self.fd is None:
            return
        data = ("\n".join(lines) + "\n").encode("utf-8")
        view, done = memoryview(data), 0
        try:
            while done < len(data):
                done += self._write(view[done:])
        except OSError as e:
            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, self.size)  # back to the last whole row (needs no new space)
                os.lseek(self.fd, self.size, os.SEEK_SET)
            raise self._error(e) from None
        self.size += len(data)
        if count:
            self.rows += len(lines)

    def _write(self, buf) -> int:  # one os.write (a test replaces it to simulate a full disk)
        return os.write(self.fd, buf)

    def sync(self) -> None:
        if self.fd is not None:
            with contextlib.suppress(OSError):
                os.fsync(self.fd)

    def close(self) -> None:
        if self.fd is not None:
            fd, self.fd = self.fd, None
            with contextlib.suppress(OSError):
                os.close(fd)
            _note_written(self.path)

    @property
    def closed(self) -> bool:
        return self.fd is None

    def __del__(self):  # a writer dropped without close(): release the file and its lock, as a file object does
        fd, self.fd = getattr(self, "fd", None), None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)


def _flock(fd: int, path: Path, holder) -> None:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            os.close(fd)
            who = holder() if holder else "another process"
            if who == "another process":
                who = lock_holder(path)
            raise OutputError(f"{str(path)!r} is being written by {who}") from None
        os.close(fd)
        raise


# --------------------------------------------------------------------------- output folders


def lock_holder(path) -> str:
    """'pid N' of the process holding the ``flock`` on ``path`` (Linux: ``/proc/locks``), else 'another process'."""
    try:
        st = os.stat(path)
        want = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
        with open("/proc/locks", encoding="ascii", errors="replace") as f:
            for line in f:
                parts = line.split()
                if len(parts) > 5 and parts[1] == "FLOCK" and parts[5] == want and parts[4].isdigit():
                    return f"pid {int(parts[4])}"
    except (OSError, ValueError, IndexError):
        pass
    return "another process"


def _folder_holder(folder: Path) -> str:
    return lock_holder(folder)


@contextlib.contextmanager
def lock_folder(folder, what: str = "--out"):
    """Hold an output folder for one writer: ``flock`` on the folder itself (no lock file to unlink).

    A folder this call created is removed again if it is still empty at the end (nothing was written).
    The folder the user named may be a symbolic link to a folder (followed, as its parents are); one
    inside another command's output folder may not (see :func:`make_folder`).
    """
    with _held_folder(Path(folder), what) as (f, _fd):
        yield f


@contextlib.contextmanager
def _held_folder(folder: Path, what: str):
    """:func:`lock_folder` yielding ``(folder, descriptor of the locked folder)``."""
    owner = _owner(folder)
    if owner is not None:  # inside another command's output folder: no symlink on the way nor at it
        _check_inside(owner[0], owner[1], folder, what)
    target = folder
    if folder.is_symlink():
        target = Path(os.path.realpath(folder))
        if not target.is_dir():
            raise OutputError(f"{what} {str(folder)!r} is a symbolic link to {str(target)!r}, not to a folder")
    elif folder.exists() and not folder.is_dir():
        raise OutputError(f"{what} {str(folder)!r} exists and is not a folder ({file_kind(folder.stat().st_mode)})")
    created = not target.exists()
    _mkdirs(target, what)
    fd = os.open(target, _DIR_FLAGS | os.O_NOFOLLOW)
    st = os.fstat(fd)
    key = (st.st_dev, st.st_ino)
    _flock(fd, folder, lambda: _folder_holder(folder))
    try:
        now = os.stat(target, follow_symlinks=False)
        if key != (now.st_dev, now.st_ino):  # removed or swapped between open and flock
            raise OutputError(f"{str(folder)!r} is being written by {_folder_holder(folder)}")
        yield folder, fd
    finally:
        if created:
            with contextlib.suppress(OSError):
                target.rmdir()  # only when empty: refused before writing anything, no empty folder left
        os.close(fd)


def _safe_member(folder: Path, name: str) -> Optional[Path]:
    """``folder/name`` if ``name`` (from a journal or manifest on disk) is a plain relative path inside it."""
    if not isinstance(name, str) or not name or name.startswith("/") or "\\" in name or "\x00" in name:
        return None
    parts = name.split("/")
    if any(p in ("", ".", "..") for p in parts) or parts[0] in (JOURNAL, MANIFEST):
        return None
    return folder.joinpath(*parts)


def _names_in(path: Path) -> List[str]:
    try:
        with open_input(path, what="output folder record", max_bytes=64 * MiB) as f:
            data = json.loads(f.read().decode("utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return []
    files = data.get("files", []) if isinstance(data, dict) else []
    names = [f.get("name") if isinstance(f, dict) else f for f in files]
    names += data.get("previous", []) if isinstance(data, dict) and isinstance(data.get("previous"), list) else []
    return [n for n in names if isinstance(n, str)]


class _Transaction:
    def __init__(self, folder: Path, what: str, fd: Optional[int] = None):
        self.folder = folder
        self.named = Path(os.path.abspath(folder))  #: the folder as the user named it
        self.root = Path(os.path.realpath(folder))  #: the folder itself (the user's symlinks followed)
        self.fd = fd  #: the locked folder's descriptor: every file below it is reached from it
        self.what = what
        self.written: Dict[str, None] = {}
        self.inputs: List[Path] = []  # the command's input files: never written over, never removed as stale
        self.previous: List[str] = []
        self.t0 = time.time_ns()
        self.t_fs = self.t0  # the file system's clock at the start: the journal's mtime (set when written)
        self._lock = threading.Lock()

    def rel(self, p) -> Optional[str]:
        """``p``'s name below the folder (a path, or already such a name), None outside or for its records."""
        if isinstance(p, str):
            r = p
        else:
            a, r = Path(os.path.abspath(p)), None
            for base in (self.named, self.root):
                if base in a.parents:
                    r = a.relative_to(base).as_posix()
                    break
            if r is None:
                return None
        return None if r in (".", "", JOURNAL, MANIFEST) else r

    def note(self, p: Path) -> None:
        r = self.rel(p)
        if r is not None and r not in self.written:
            with self._lock:
                self.written[r] = None
            self.save_journal()

    def save_journal(self) -> None:
        data = {"state": "incomplete", "pid": os.getpid(), "started_ns": self.t0,
                "note": "the command writing this folder has not finished (or was interrupted): "
                        "its files are not a complete result",
                "files": list(self.written), "previous": self.previous}
        _plain_write(self.folder / JOURNAL, json.dumps(data, indent=1) + "\n", self.fd)

    def refuse_links(self) -> None:
        """Refuse a symbolic link anywhere in the folder (bounded walk), the command's own inputs apart."""
        n = 0
        for root, dirs, names in os.walk(self.folder):
            for nm in dirs + names:
                p = Path(root) / nm
                n += 1
                if n > MAX_INPUT_FILES:
                    return
                if p.is_symlink() and not any(Path(os.path.abspath(i)) == Path(os.path.abspath(p))
                                              for i in self.inputs):
                    raise OutputError(f"{self.what} {str(self.folder)!r}: {str(p)!r} is a symbolic link (to "
                                      f"{os.readlink(p)!r}) inside the output folder; refusing to write through it "
                                      f"(a folder a command owns holds no links)")

    def scan(self) -> None:
        """Files under the folder changed since the start (written by hands other than this module's)."""
        n = 0
        for root, dirs, names in os.walk(self.folder):
            for nm in names:
                p = Path(root) / nm
                n += 1
                if n > MAX_INPUT_FILES:
                    return
                try:
                    st = os.lstat(p)
                except OSError:
                    continue
                if stat.S_ISREG(st.st_mode) and st.st_mtime_ns >= self.t_fs:
                    r = self.rel(p)
                    if r is not None and not nm.endswith(".part"):
                        self.written.setdefault(r, None)

    def remove_stale(self) -> List[str]:
        removed = []
        inputs = input_files(self.inputs)
        for name in dict.fromkeys(self.previous):
            if name in self.written:
                continue
            p = _safe_member(self.folder, name)
            if p is None or any(_same(p, i) for i in inputs):
                continue
            if self._unlink_below(name.split("/")):
                removed.append(name)
        return removed

    def _unlink_below(self, parts: List[str]) -> bool:
        """Remove the file ``parts`` below the folder, reached without following a link (a folder on the way
        replaced by a symlink since the earlier run removes nothing where it points)."""
        fd = os.dup(self.fd) if self.fd is not None else os.open(self.folder, _DIR_FLAGS)
        try:
            for part in parts[:-1]:
                nfd = os.open(part, _DIR_FLAGS | os.O_NOFOLLOW, dir_fd=fd)
                os.close(fd)
                fd = nfd
            mode = os.stat(parts[-1], dir_fd=fd, follow_symlinks=False).st_mode
            if stat.S_ISREG(mode) or stat.S_ISLNK(mode):
                os.unlink(parts[-1], dir_fd=fd)
                return True
        except OSError:
            pass
        finally:
            os.close(fd)
        return False

    def manifest(self, removed: List[str]) -> str:
        files = []
        for name in sorted(self.written):
            p = self.folder / name
            try:
                with open_input(p, what="output", max_bytes=1 << 40) as f:
                    h, size = hashlib.sha256(), 0
                    for chunk in iter(lambda: f.read(MiB), b""):
                        h.update(chunk)
                        size += len(chunk)
            except OSError:
                continue  # written, then removed again by the command itself
            files.append({"name": name, "bytes": size, "sha256": h.hexdigest()})
        return json.dumps({"state": "complete", "pid": os.getpid(), "started_ns": self.t0,
                           "finished_ns": time.time_ns(), "files": files, "removed_stale": removed},
                          indent=1) + "\n"


def _plain_write(path: Path, text: str, dfd: Optional[int] = None) -> None:
    """A small bookkeeping file in the folder ``dfd`` (default: ``path``'s), replaced whole (a new file +
    rename), not noted in any transaction."""
    own = dfd is None
    dfd = os.open(path.parent, _DIR_FLAGS) if own else dfd
    try:
        with contextlib.suppress(FileNotFoundError):
            if not stat.S_ISREG(os.stat(path.name, dir_fd=dfd, follow_symlinks=False).st_mode):
                raise OutputError(f"{str(path)!r} is a symbolic link or not a regular file; refusing to replace it")
        fd, tmp = _temp_in(dfd, path.name)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
                os.fchmod(f.fileno(), 0o644 & ~_umask())
            os.replace(tmp, path.name, src_dir_fd=dfd, dst_dir_fd=dfd)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp, dir_fd=dfd)
            raise
    finally:
        if own:
            os.close(dfd)


@contextlib.contextmanager
def output_folder(folder, what: str = "--out", inputs: Iterable = ()):
    """:func:`lock_folder`, transactional: incomplete until the final manifest, no stale files of an earlier run.

    While the block runs the folder holds the journal ``vrtcosim-incomplete.json`` (and no manifest);
    on success the files of an earlier run that this one did not write again are removed and the
    manifest ``vrtcosim-manifest.json`` replaces the journal.  On an error or a signal the journal stays
    (naming what this run wrote), unless nothing was written: then the folder is as it was.
    ``inputs``: the command's input files; one inside the folder is never written over nor removed.
    """
    with _tx_lock:
        outer = _transactions.get(Path(os.path.realpath(folder)))
    if outer is not None:  # nested (the command's transaction around the API's): the outer one commits
        outer.inputs += [Path(i) for i in inputs if i is not None]
        yield Path(folder)
        return
    with _held_folder(Path(folder), what) as (f, fd):
        tx = _Transaction(Path(f), what, fd)
        tx.inputs = [Path(i) for i in inputs if i is not None]
        tx.refuse_links()  # before any work: a link planted in the folder is named now, not after an hour
        journal, manifest = tx.folder / JOURNAL, tx.folder / MANIFEST
        old_manifest = manifest.read_bytes() if manifest.is_file() and not manifest.is_symlink() else None
        tx.previous = list(dict.fromkeys(_names_in(journal) + _names_in(manifest)))
        had_journal = journal.exists()
        tx.save_journal()
        tx.t_fs = os.stat(journal).st_mtime_ns
        with contextlib.suppress(OSError):
            os.unlink(MANIFEST, dir_fd=fd)
        with _tx_lock:
            _transactions[tx.root] = tx
        try:
            yield f
        except BaseException:
            with _tx_lock:
                _transactions.pop(tx.root, None)
            with contextlib.suppress(OSError):
                tx.scan()
            if not tx.written:  # nothing written: leave the folder as it was
                with contextlib.suppress(OSError):
                    if old_manifest is not None:
                        _plain_write(manifest, old_manifest.decode("utf-8", "replace"), fd)
                    if not had_journal:
                        os.unlink(JOURNAL, dir_fd=fd)
            else:
                with contextlib.suppress(OSError):
                    tx.save_journal()
            raise
        with _tx_lock:
            _transactions.pop(tx.root, None)
        tx.scan()
        removed = tx.remove_stale()
        _plain_write(manifest, tx.manifest(removed), fd)
        os.unlink(JOURNAL, dir_fd=fd)


def transactional(arg: str = "out", what: str = "out"):
    """Decorate a function writing into the folder named by its argument ``arg``: it runs in :func:`output_folder`."""
    def deco(fn):
        sig = inspect.signature(fn)

        @functools.wraps(fn)
        def run(*a, **kw):
            folder = sig.bind(*a, **kw).arguments[arg]
            with output_folder(folder, what):
                return fn(*a, **kw)

        return run

    return deco


def folder_state(folder) -> str:
    """'complete' (a manifest, no journal), 'incomplete' (a journal) or 'unknown' (neither)."""
    folder = Path(folder)
    if (folder / JOURNAL).exists():
        return "incomplete"
    return "complete" if (folder / MANIFEST).is_file() else "unknown"


__all__ = ["JOURNAL", "MANIFEST", "MAX_INPUT_FILES", "OutputError", "input_files", "check_output", "make_folder",
           "replace_at_end", "write_bytes", "write_text", "write_json", "StreamFile", "lock_holder", "lock_folder",
           "output_folder", "transactional", "folder_state"]
