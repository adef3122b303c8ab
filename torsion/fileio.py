"""Writing files safely: atomic writes, inputs never overwritten, results folders as units of work.

- :func:`write_atomic` / :func:`atomic_path`: a temporary file in the target's folder (its name
  within ``NAME_MAX``), then one ``os.replace``; the file gets the mode a plain ``open`` would
  give under the process's umask (not ``mkstemp``'s 0600).
- :mod:`torsion.output_checks`: outputs checked against the command's inputs and for being
  writable, before any work. An error of the atomic writer names the file asked for, never its
  hidden temporary.
- :func:`results_stage`: a stage (ingest, calibrate …) holds a lock on its folder (a second
  writer is refused), journals every file it writes (``.torsion-journal``: while it exists the
  folder is incomplete), removes files an earlier run of the same stage wrote and this run did
  not, never touches other files, and writes its index ``.torsion-stage.json`` last.
- A results folder trusts nothing it did not write: the index and the journal record each file
  with its size and SHA-256; a path read back from them is used only if it lies inside the
  folder (no ``..``, no symlinked sub-folder on the way), is a regular file with the recorded
  size and hash, and is none of the command's inputs. Anything else is left alone, with a
  warning (:data:`STAGE_WARNINGS`). A stage refuses to write through a symlinked sub-folder.
- Outputs are regular files: an existing device, FIFO, socket or folder as an output path is
  refused (:func:`check_output_kind`); ``-`` writes the file to the standard output.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import secrets
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from torsion.errors import OutputError

NAME_MAX = 255
LOCK_NAME = ".torsion.lock"
JOURNAL_NAME = ".torsion-journal"
INDEX_NAME = ".torsion-stage.json"

# suffixes of measured data, every format ingest reads (ingest/readers.py FORMATS): never
# overwritten by a command without --force (a speed CSV and an NPZ archive too)
LOG_SUFFIXES = {".mcap", ".mf4", ".mdf", ".blf", ".asc", ".trc", ".log", ".csv", ".npy", ".npz"}
STDOUT = "-"  # an output path meaning the standard output
STDOUT_STREAMS: list = []  # the real standard output while the command's lines go to stderr

# warnings of the results stages of this command (an index entry not trusted …): the command
# hands them to its notices (torsion.cli.main)
STAGE_WARNINGS: list[str] = []

# (st_dev, st_ino) -> path of every input of the running command: no atomic write replaces one
_PROTECTED: dict[tuple[int, int], Path] = {}

# in an input folder, files of these kinds are outputs (report.html, recording.rrd, plots)
DATA_SUFFIXES_SKIPPED = {".html", ".rrd", ".png", ".svg"}


def protect_inputs(inputs: Iterable[str | os.PathLike]) -> None:
    """Register the command's inputs (files, and the data files in input folders)."""
    for value in inputs:
        if value is None or str(value) == "":
            continue
        source = Path(value)
        paths = (
            (p for p in _files_under(source) if p.suffix.lower() not in DATA_SUFFIXES_SKIPPED)
            if source.is_dir()
            else [source]
        )
        for p in paths:
            with contextlib.suppress(OSError):
                st = p.stat()
                _PROTECTED[(st.st_dev, st.st_ino)] = p


def clear_protected() -> None:
    _PROTECTED.clear()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temp_name(path: Path) -> Path:
    """A hidden temporary name next to ``path``, within NAME_MAX bytes whatever its length."""
    tag = secrets.token_hex(4)
    stem = path.name
    room = NAME_MAX - len(f"..{tag}.tmp".encode())
    encoded = stem.encode("utf-8", "surrogateescape")
    if len(encoded) > room:
        stem = encoded[:room].decode("utf-8", "ignore")
    return path.with_name(f".{stem}.{tag}.tmp")


def _kind_of(mode: int) -> str | None:
    """The kind of a non-regular file (``"a FIFO"`` …), None for a regular file."""
    import stat

    for test, name in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return None if stat.S_ISREG(mode) else "not a regular file"


def check_output_kind(path: str | os.PathLike, option: str = "") -> None:
    """An existing output path (through symlinks) must be a regular file: a device, FIFO,
    socket or folder is refused (an atomic rename would replace ``/dev/null`` itself)."""
    if str(path) == STDOUT:
        return
    try:
        st = os.stat(path)
    except OSError:
        return  # does not exist (yet), or a dangling symlink: a new file
    kind = _kind_of(st.st_mode)
    if kind is not None:
        name = f"{option} {path}" if option else str(path)
        raise OutputError(
            f"{name}: is {kind}; outputs are regular files (give a file name"
            + (", or - for the standard output)" if kind != "a folder" else " inside it)")
        )


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path`` in one rename.

    ``-`` writes to the standard output instead (through a temporary file)."""
    if str(path) == STDOUT:
        yield from _to_stdout()
        return
    path = Path(path)
    source = _protected_input(path) if _PROTECTED else None
    if source is not None:
        raise OutputError(f"{path}: is the input {source}; refusing to overwrite an input")
    check_output_kind(path)
    for stage in _ACTIVE:
        stage.check_path(path)
    tmp = temp_name(path)
    with _naming(path, tmp):
        path.parent.mkdir(parents=True, exist_ok=True)
        _journal(path)
        if not _ACTIVE:  # a stage removes its own orphans when it opens (its parts share the name)
            _remove_dead_temps(path)
        # the temporary exists, held by an open-file lock (flock: kept while its writer lives,
        # even when the writer opens and closes it by name): a killed writer's temporary is told
        # from a running one's, and the next write of the same file removes it
        holder = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600)
    _flock(holder)
    try:
        with _naming(path, tmp):
            yield tmp
            if tmp.exists():
                os.chmod(tmp, 0o666 & ~_umask())
            os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    finally:
        os.close(holder)
    _journal_done(path)


@contextlib.contextmanager
def _naming(path: Path, tmp: Path) -> Iterator[None]:
    """An OSError about the hidden temporary ``tmp`` (or a write error naming no file: a full
    disk, a quota, a read-only file system) names the file the user asked for, ``path``,
    instead; same type and errno (callers may catch it)."""
    try:
        yield
    except OSError as exc:
        about_tmp = exc.filename in (str(tmp), tmp) or (
            exc.filename is None and exc.errno in _WRITE_ERRNOS
        )
        if not about_tmp or exc.errno is None:
            raise
        raise type(exc)(exc.errno, exc.strerror, str(path)) from None


_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO}


def _flock(fd: int, blocking: bool = True) -> bool:
    import fcntl

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
    except OSError:
        return False
    return True


def _remove_dead_temps(path: Path) -> None:
    """Temporaries of ``path`` (``.<name>.<8 hex>.tmp``) that no living writer holds: what a
    killed command left behind."""
    prefix = temp_name(path).name[:-13]
    with contextlib.suppress(OSError):
        candidates = [
            c
            for c in path.parent.glob(".*.tmp")
            if c.name.startswith(prefix) and len(c.name) == len(prefix) + 13
        ]
        for candidate in candidates:
            if candidate.is_symlink() or not candidate.is_file():
                continue
            try:
                fd = os.open(candidate, os.O_RDONLY | os.O_CLOEXEC | os.O_NOFOLLOW)
            except OSError:
                continue
            try:
                if _flock(fd, blocking=False):  # nobody holds it: its writer is gone
                    with contextlib.suppress(OSError):
                        candidate.unlink()
            finally:
                os.close(fd)


def _to_stdout() -> Iterator[Path]:
    import shutil
    import sys
    import tempfile

    with tempfile.TemporaryDirectory(prefix="torsion-") as folder:
        tmp = Path(folder) / "output"
        yield tmp
        stream = STDOUT_STREAMS[-1] if STDOUT_STREAMS else sys.stdout
        stream.flush()
        out = getattr(stream, "buffer", None)
        with open(tmp, "rb") as handle:
            if out is not None:
                shutil.copyfileobj(handle, out)
                out.flush()
            else:  # a text stream (captured output)
                stream.write(handle.read().decode("utf-8", "replace"))
                stream.flush()


def _protected_input(path: Path) -> Path | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return _PROTECTED.get((st.st_dev, st.st_ino))


def write_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename); returns ``path``.
    ``-``: to the standard output."""
    if str(path) == STDOUT:
        with atomic_path(STDOUT) as tmp:
            tmp.write_bytes(data)
        return Path(STDOUT)
    path = Path(path)
    with atomic_path(path) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_TRUNC)
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    return write_atomic(path, text.encode("utf-8"))


def json_ready(value: Any) -> Any:
    """``value`` with NaN and infinity as None (JSON has neither), tuples as lists, arrays as
    lists, keys as text."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if hasattr(value, "tolist"):
        return json_ready(value.tolist())
    return value


def write_json(path: str | os.PathLike, payload: Any) -> Path:
    """``payload`` as indented JSON (NaN as null, :func:`json_ready`), written atomically."""
    text = json.dumps(json_ready(payload), indent=2, allow_nan=False)
    return write_atomic(path, (text + "\n").encode("utf-8"))


def read_toml(path: str | os.PathLike, error: type[Exception], what: str = "file") -> dict:
    """The table of a TOML file; a problem is an ``error`` naming the file: ``"{what} {path}
    does not exist"``, not UTF-8 text, or malformed TOML (tomllib's message: line and column).
    The one TOML reader with errors (parameter sets, targets, manifests, campaigns)."""
    import tomllib

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{what} {path} does not exist") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text ({exc})") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: malformed TOML: {exc}") from None


# --- text tables ------------------------------------------------------------------------------

CSV_BLOCK_VALUES = 1 << 16  # values formatted per string operation (bounds its memory)


def write_csv_rows(handle, matrix, fmt: str = "%.17g") -> None:
    """Write the rows of a 1-D or 2-D real array to the text ``handle`` as comma-separated
    values, each formatted with ``fmt``: the same text as ``numpy.savetxt(handle, matrix,
    delimiter=",", fmt=fmt)`` (``nan``, ``inf`` included), a block of rows per string operation
    instead of one per row (about twice as fast; a block holds about :data:`CSV_BLOCK_VALUES`
    values, whatever the width)."""
    import numpy as np

    matrix = np.asarray(matrix)
    if np.iscomplexobj(matrix):
        raise ValueError("write_csv_rows: complex values (write the real and imaginary parts)")
    matrix = matrix.astype(np.float64, copy=False) if matrix.dtype.kind == "f" else matrix
    if matrix.ndim == 1:
        matrix = matrix[:, None]
    if matrix.ndim != 2:
        raise ValueError(f"write_csv_rows: expected a 1-D or 2-D array, got {matrix.ndim}-D")
    columns = matrix.shape[1]
    if not columns:
        handle.write("\n" * len(matrix))
        return
    row = ",".join([fmt] * columns) + "\n"
    step = max(1, CSV_BLOCK_VALUES // columns)
    for first in range(0, len(matrix), step):
        block = matrix[first : first + step]
        handle.write((row * len(block)) % tuple(block.ravel().tolist()))


# --- names from data ------------------------------------------------------------------------


def safe_file_name(name: str, limit: int = 120) -> str:
    """A name from data (channel, run) as one file name: no folder parts, no dots in front.

    Everything but letters, digits, ``_ - . +`` becomes ``_``, runs of dots too, so ``..`` cannot
    survive; a changed or long name gets a short hash so that two names stay distinct. A final
    extension (``.png``) is kept.
    """
    import hashlib
    import re

    original = str(name)
    stem, dot, extension = original.rpartition(".")
    if not dot or not re.fullmatch(r"[A-Za-z0-9]{1,8}", extension) or not stem:
        stem, extension = original, ""
    text = re.sub(r"[^A-Za-z0-9_.+-]+", "_", stem)
    text = re.sub(r"\.{2,}", "_", text).strip("._") or "unnamed"
    if text != stem or len(text) > limit:
        digest = hashlib.sha1(original.encode("utf-8", "surrogateescape")).hexdigest()[:8]
        text = f"{text[: limit - 9]}_{digest}"
    return f"{text}.{extension}" if extension else text


def inside(folder: str | os.PathLike, name: str) -> Path:
    """``folder / safe_file_name(name)``, checked to resolve inside ``folder``."""
    base = Path(folder)
    path = base / safe_file_name(name)
    if not path.resolve().is_relative_to(base.resolve()):  # pragma: no cover - defensive
        raise OutputError(f"{name!r}: would be written outside {folder}")
    return path


# --- inputs are never outputs --------------------------------------------------------------


def _files_under(folder: Path, limit: int = 20000) -> Iterator[Path]:
    count = 0
    for root, _dirs, files in os.walk(folder):
        for name in files:
            count += 1
            if count > limit:
                return
            yield Path(root) / name


# --- results folders as units of work ---------------------------------------------------------

_ACTIVE: list[Stage] = []


def _journal(path: Path) -> None:
    for stage in _ACTIVE:
        stage.record(path)


def _journal_done(path: Path) -> None:
    for stage in _ACTIVE:
        stage.record_done(path)


def will_write(path: str | os.PathLike) -> None:
    """Record in the running stage's journal that ``path`` will be written (before writing its
    temporaries by hand), so that a crash's leftovers are removed by the next run."""
    _journal(Path(path))


def file_digest(path: str | os.PathLike) -> tuple[int, str]:
    """(size in bytes, SHA-256 hex) of a file."""
    import hashlib

    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as handle:
        while block := handle.read(1 << 20):
            size += len(block)
            digest.update(block)
    return size, digest.hexdigest()


def _stage_warn(text: str) -> None:
    if text not in STAGE_WARNINGS:
        STAGE_WARNINGS.append(text)


class Stage:
    """One run of a stage in its results folder (use :func:`results_stage`)."""

    def __init__(self, folder: Path, name: str, keep_stale: bool) -> None:
        self.folder = folder
        self.root = folder.resolve()
        self.name = name
        self.keep_stale = keep_stale
        self.written: set[str] = set()
        self.records: dict[str, dict] = {}  # rel -> {"size", "sha256"} of the files written
        self.previous: dict[str, dict] = {}  # rel -> record of the earlier run's trusted files
        self._journal_handle = None
        self._lock_fd: int | None = None

    def _relative(self, path: Path) -> str | None:
        """``path`` relative to the folder (lexically, symlinks not followed), or None."""
        absolute = Path(os.path.abspath(path))
        base = Path(os.path.abspath(self.folder))
        if absolute == base or not absolute.is_relative_to(base):
            return None
        return absolute.relative_to(base).as_posix()

    def check_path(self, path: Path) -> None:
        """A stage writes through no symlinked sub-folder of its folder (it would write outside
        it)."""
        rel = self._relative(path)
        if rel is None:
            return
        current = Path(os.path.abspath(self.folder))
        for part in rel.split("/")[:-1]:
            current = current / part
            if current.is_symlink():
                raise OutputError(
                    f"{current}: a symlinked folder inside the results folder {self.folder}; "
                    "refusing to write through it (it leads outside the folder): remove the link"
                )

    def _journal_line(self, entry: dict, durable: bool = True) -> None:
        """One journal line, flushed (a killed process's line is in the kernel's cache, read by
        the next run); ``durable`` also fsyncs it, for a crash of the machine."""
        self._journal_handle.write(json.dumps(entry) + "\n")
        self._journal_handle.flush()
        if durable:
            os.fsync(self._journal_handle.fileno())

    def record(self, path: Path) -> None:
        rel = self._relative(path)
        if rel is None or rel in self.written or self._journal_handle is None:
            return  # not inside this stage's folder, or known
        self.written.add(rel)
        self._journal_line({"path": rel})

    def record_done(self, path: Path) -> None:
        """``path`` is written: its size and hash go to the journal (and the index)."""
        rel = self._relative(path)
        if rel is None or rel not in self.written or self._journal_handle is None:
            return
        with contextlib.suppress(OSError):
            size, sha = file_digest(path)
            self.records[rel] = {"size": size, "sha256": sha}
            # flushed, not fsynced (one fsync per file written: its announcement, issue 29):
            # a machine crash that loses this line leaves the file announced only, which the
            # next run neither trusts nor removes, and rewrites; the index, written last by
            # write_atomic (fsynced), is what records a finished stage's files durably
            self._journal_line({"path": rel, "size": size, "sha256": sha}, durable=False)

    # a POSIX record lock: the kernel releases it when the process dies (even under kill -9),
    # and worker processes forked by the stage (a local executor's pool) do not inherit it
    def _lock(self) -> None:
        import fcntl

        path = self.folder / LOCK_NAME
        check_output_kind(path)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o666 & ~_umask())
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                holder = ""
                with contextlib.suppress(OSError):
                    holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip()
                os.close(fd)
                raise OutputError(
                    f"{self.folder}: another torsion command is writing this results folder"
                    + (f" ({holder})" if holder else "")
                    + "; wait for it to finish or choose another folder"
                ) from None
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{self.name} pid {os.getpid()}".encode())
        self._lock_fd = fd

    def _read_previous(self) -> tuple[dict[str, dict], set[str]]:
        """What the index and the journal say an earlier run of this stage wrote: records with
        size and hash (trusted after :meth:`_trusted`), and paths announced without one (an
        interrupted write: only its temporaries are removed)."""
        records: dict[str, dict] = {}
        announced: set[str] = set()
        index = self.folder / INDEX_NAME
        with contextlib.suppress(OSError, ValueError, AttributeError, TypeError):
            data = json.loads(_read_small(index))
            stage = data.get("stages", {}).get(self.name, {})
            found = stage.get("records", {})
            if isinstance(found, dict):
                records.update({str(k): v for k, v in found.items() if isinstance(v, dict)})
            listed = [str(f) for f in stage.get("files", []) if str(f) not in records]
            if listed:
                _stage_warn(
                    f"{index}: {len(listed)} file(s) listed without a size and hash (not "
                    f"written by this workbench, e.g. {listed[0]!r}); left alone"
                )
        journal = self.folder / JOURNAL_NAME
        with contextlib.suppress(OSError, ValueError, AttributeError, TypeError):
            lines = _read_small(journal).splitlines()
            if lines and lines[0].startswith("#"):
                header = json.loads(lines[0][1:])
                if header.get("stage") == self.name:
                    for line in lines[1:]:
                        with contextlib.suppress(ValueError, AttributeError, TypeError):
                            entry = json.loads(line)
                            rel = str(entry["path"])
                            if "sha256" in entry:
                                records[rel] = {"size": entry["size"], "sha256": entry["sha256"]}
                            else:
                                announced.add(rel)
        return records, announced

    def _trusted(self, rel: str, record: dict | None) -> bool:
        """``rel`` lies inside the folder (no ``..``, no symlink on the way, itself no symlink),
        is a regular file of the recorded size and hash, and is none of the inputs."""
        if not isinstance(rel, str) or not rel or rel.startswith("/") or "\x00" in rel:
            return False
        parts = rel.split("/")
        if any(part in ("", ".", "..") for part in parts):
            return False
        current = Path(self.folder)
        for part in parts:
            current = current / part
            if current.is_symlink():
                return False
        if not current.resolve().is_relative_to(self.root) or not current.is_file():
            return False
        if _PROTECTED:
            st = current.stat()
            if (st.st_dev, st.st_ino) in _PROTECTED:
                return False
        if record is None:
            return True  # announced only: its temporaries may go, the file itself stays
        try:
            return file_digest(current) == (int(record["size"]), str(record["sha256"]))
        except (OSError, KeyError, ValueError, TypeError):
            return False

    def _previous_files(self) -> tuple[dict[str, dict], set[str]]:
        records, announced = self._read_previous()
        trusted: dict[str, dict] = {}
        refused = []
        for rel, record in records.items():
            if self._trusted(rel, record):
                trusted[rel] = record
            elif (self.folder / rel).exists() or ".." in rel.split("/") or rel.startswith("/"):
                refused.append(rel)
        if refused:
            _stage_warn(
                f"{self.folder}: {len(refused)} file(s) named by the folder's index or journal "
                f"are not what this workbench wrote there (outside the folder, changed since, "
                f"or an input), e.g. {refused[0]!r}; left alone"
            )
        temps = {rel for rel in announced if self._inside_lexically(rel)}
        return trusted, temps

    def _inside_lexically(self, rel: str) -> bool:
        parts = rel.split("/")
        if not rel or rel.startswith("/") or any(p in ("", ".", "..") for p in parts):
            return False
        current = Path(self.folder)
        for part in parts[:-1]:
            current = current / part
            if current.is_symlink():
                return False
        return True

    def _remove_orphan_temps(self, files: Iterable[str]) -> None:
        """Temporary files of an interrupted write (``.<name>.<8 hex>.tmp``) of a stage file."""
        for rel in files:
            target = self.folder / rel
            parent = target.parent
            if not parent.is_dir() or parent.is_symlink():
                continue
            prefix = temp_name(target).name[:-13]
            for candidate in parent.glob(".*.tmp"):
                name = candidate.name
                if (
                    name.startswith(prefix)
                    and len(name) == len(prefix) + 13
                    and candidate.is_file()
                    and not candidate.is_symlink()
                ):
                    with contextlib.suppress(OSError):
                        candidate.unlink()

    def open(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        self._lock()
        self.previous, announced = self._previous_files()
        self._remove_orphan_temps(set(self.previous) | announced)
        header = {"stage": self.name, "pid": os.getpid(), "started": time.time()}
        journal = self.folder / JOURNAL_NAME
        check_output_kind(journal)
        with contextlib.suppress(FileNotFoundError):
            if journal.is_symlink():
                journal.unlink()  # never write through a planted link
        self._journal_handle = open(journal, "w", encoding="utf-8")
        self._journal_handle.write("#" + json.dumps(header) + "\n")
        for rel in sorted(self.previous):
            # earlier files stay listed until the index replaces them: a crash keeps them known
            self._journal_handle.write(json.dumps({"path": rel, **self.previous[rel]}) + "\n")
        self._journal_handle.flush()
        os.fsync(self._journal_handle.fileno())
        self.written = set()
        self.records = {}

    def commit(self) -> None:
        stale = set() if self.keep_stale else set(self.previous) - self.written
        for rel in sorted(stale):
            if not self._trusted(rel, self.previous[rel]):
                continue  # changed since it was checked: left alone
            with contextlib.suppress(OSError):
                (self.folder / rel).unlink()
        kept = {rel: rec for rel, rec in self.records.items() if rel in self.written}
        if self.keep_stale:
            kept = {**{r: v for r, v in self.previous.items() if r not in kept}, **kept}
        index = self.folder / INDEX_NAME
        data: dict[str, Any] = {"format": 2, "stages": {}}
        with contextlib.suppress(OSError, ValueError):
            old = json.loads(_read_small(index))
            if isinstance(old, dict) and isinstance(old.get("stages"), dict):
                data = {**old, "format": 2}
        data["stages"][self.name] = {
            "files": sorted(kept),
            "records": {rel: kept[rel] for rel in sorted(kept)},
            "completed": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        handle, self._journal_handle = self._journal_handle, None  # the index is not journaled
        write_atomic(index, (json.dumps(data, indent=1) + "\n").encode())
        handle.close()
        (self.folder / JOURNAL_NAME).unlink()

    def close(self) -> None:
        if self._journal_handle is not None:
            self._journal_handle.close()
            self._journal_handle = None
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None


def _read_small(path: Path, limit: int = 64 << 20) -> str:
    """A regular file's text, at most ``limit`` bytes (an index is never larger)."""
    if path.is_symlink() or not path.is_file():
        raise OSError(f"{path}: not a regular file")
    with open(path, "rb") as handle:
        data = handle.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f"{path}: larger than {limit} bytes")
    return data.decode("utf-8")


@contextlib.contextmanager
def results_stage(folder: str | os.PathLike, name: str, *, keep_stale: bool = False):
    """Run a stage in ``folder`` as a unit of work (see the module docstring).

    On an exception the journal stays: the folder is reported incomplete until a re-run.
    ``keep_stale`` (a resumed run) keeps the files of the earlier run.
    """
    stage = Stage(Path(folder), name, keep_stale)
    stage.open()
    _ACTIVE.append(stage)
    try:
        yield stage
        _ACTIVE.remove(stage)
        stage.commit()
    finally:
        if stage in _ACTIVE:
            _ACTIVE.remove(stage)
        stage.close()


def incomplete_stage(folder: str | os.PathLike) -> str | None:
    """The name of the stage whose run in ``folder`` did not finish, or None."""
    journal = Path(folder) / JOURNAL_NAME
    if not journal.is_file():
        return None
    try:
        first = journal.read_text(encoding="utf-8").splitlines()[0]
        return str(json.loads(first[1:]).get("stage", "unknown"))
    except (OSError, ValueError, IndexError):
        return "unknown"
