"""Outputs that never lie: every file valve2d writes is written atomically.

A file is first written in full to a hidden temporary file in its target folder
(`.NAME.tmp-HOST-PID-RANDOM.SUFFIX`), flushed and fsync'ed, then renamed over
the target with `os.replace` (atomic on POSIX within one file system) and the
folder is fsync'ed. A run that fails or is interrupted (Ctrl-C, SIGTERM, an
exception) removes its temporary file and leaves the earlier output exactly as
it was; a run killed outright (SIGKILL, power loss) leaves at most its hidden
temporary file, which the next write of the same output removes.

Files that belong together (a recording's CSV and its JSON sidecar) are staged
one by one and then committed together (`commit(a, b, ...)`), renamed in the
order given under an exclusive `flock` of their folder, with the folder
fsync'ed between renames: two concurrent writers of the same output commit one
after the other, so the folder always ends with one writer's complete set, and
a reader that takes the shared lock (`folder_lock(..., shared=True)`) never
sees half of one. What a crash between two renames leaves is made visible by
the caller's order (recording.py journals its pair through a sidecar marked
incomplete).

Output paths are checked before any work (`check_output_file`,
`prepare_output_dir`): an output file's folder must exist and accept a new
file; an output folder is created (with its parents) if missing and must accept
a new file; an existing output without write permission is refused rather than
silently replaced. The check tries to create a file, so it also holds for root,
for whom permission bits do not stop a write.

Test hook (harmless when unset): the environment variable
`VALVE2D_TEST_PAUSE_WRITE = POINT:GLOB:FLAG[:SECONDS]` makes a writer whose
target file name matches GLOB stop at POINT (`half`: a recording's temporary
CSV half written; `staged`: any temporary file written in full, not yet
renamed; `commit`: before each rename of a set but the first), create the file
FLAG and sleep (120 s, or SECONDS), so that a test can interrupt or kill it at
a known point, or hold it there while another writer runs.
"""
from __future__ import annotations

import contextlib
import fnmatch
import json
import math
import os
import secrets
import socket
import time
from pathlib import Path

from .errors import Valve2dError

__all__ = [
    "PAUSE_ENV", "Staged", "stage", "commit", "atomic_open", "write_text", "write_json", "save_figure",
    "folder_lock", "check_output_file", "prepare_output_dir", "jsonable", "pause_point",
]

PAUSE_ENV = "VALVE2D_TEST_PAUSE_WRITE"
_PAUSE_S = 120.0
_TMP_MARK = ".tmp-"

try:   # POSIX advisory locks; elsewhere commits are still atomic file by file
    import fcntl
except ImportError:  # pragma: no cover - not on Linux
    fcntl = None


def _host() -> str:
    return "".join(c for c in socket.gethostname() if c.isalnum())[:32] or "host"


def _temp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}{_TMP_MARK}{_host()}-{os.getpid()}-{secrets.token_hex(4)}{path.suffix}")


def _remove_stale_temps(path: Path) -> None:
    """Remove temporary files of `path` left by killed writers of this host."""
    prefix = f".{path.name}{_TMP_MARK}{_host()}-"
    try:
        candidates = [p for p in path.parent.iterdir() if p.name.startswith(prefix)]
    except OSError:
        return
    for p in candidates:
        try:
            pid = int(p.name[len(prefix):].split("-", 1)[0])
        except ValueError:
            continue
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
            continue            # its writer is alive
        except ProcessLookupError:
            pass
        except OSError:
            continue
        with contextlib.suppress(OSError):
            p.unlink()


def pause_point(point: str, path: Path) -> None:
    """The test hook of the module docstring; does nothing unless PAUSE_ENV is set."""
    spec = os.environ.get(PAUSE_ENV)
    if not spec:
        return
    fields_ = spec.split(":")
    if len(fields_) < 3 or fields_[0] != point or not fnmatch.fnmatch(Path(path).name, fields_[1]):
        return
    Path(fields_[2]).write_text(f"{os.getpid()}\n")
    time.sleep(float(fields_[3]) if len(fields_) > 3 else _PAUSE_S)


def _write_error(path: Path, exc: OSError) -> Valve2dError:
    return Valve2dError(f"{path}: cannot write ({exc.strerror or exc})")


class Staged:
    """A file written in full to its temporary name, waiting for `commit`."""

    def __init__(self, path: Path, tmp: Path):
        self.path, self.tmp = path, tmp

    def discard(self) -> None:
        with contextlib.suppress(OSError):
            self.tmp.unlink()


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def stage(path, write) -> Staged:
    """Write `path`'s content to its temporary file by calling `write(tmp_path)`
    (which must create that file), fsync it and return it staged. Any failure,
    including KeyboardInterrupt, removes the temporary file."""
    path = Path(path)
    _remove_stale_temps(path)
    tmp = _temp_name(path)
    staged = Staged(path, tmp)
    try:
        write(tmp)
        _fsync_path(tmp)
        pause_point("staged", path)
    except OSError as exc:
        staged.discard()
        raise _write_error(path, exc) from None
    except BaseException:
        staged.discard()
        raise
    return staged


@contextlib.contextmanager
def folder_lock(folder, shared: bool = False):
    """An advisory lock on a folder (flock on the folder itself: no lock file)."""
    if fcntl is None:
        yield
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        yield           # a reader of a folder it cannot open gets its own error later
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)     # closing releases the lock


def commit(*staged: Staged) -> None:
    """Rename staged files over their targets, in the order given, as one unit
    for other valve2d writers (under the exclusive lock of their folder)."""
    folders = sorted({str(s.path.parent) for s in staged})
    pending = list(staged)
    try:
        with contextlib.ExitStack() as stack:
            for folder in folders:
                stack.enter_context(folder_lock(folder))
            for k, s in enumerate(staged):
                if k:
                    with contextlib.suppress(OSError):   # the rename before is durable first
                        _fsync_path(s.path.parent)
                    pause_point("commit", s.path)
                try:
                    os.replace(s.tmp, s.path)
                except OSError as exc:
                    raise _write_error(s.path, exc) from None
                pending.remove(s)
            for folder in folders:
                with contextlib.suppress(OSError):
                    _fsync_path(Path(folder))
    finally:
        for s in pending:
            s.discard()


@contextlib.contextmanager
def atomic_open(path, mode: str = "w", newline: str | None = ""):
    """Open `path` for writing through a temporary file; committed on a clean exit.

        with atomic_open("out.csv") as fh:
            fh.write(...)
    """
    path = Path(path)
    holder = {}

    def write(tmp):
        holder["fh"] = open(tmp, mode, newline=newline) if "b" not in mode else open(tmp, mode)

    staged = stage(path, write)
    fh = holder["fh"]
    try:
        yield fh
        fh.flush()
        os.fsync(fh.fileno())
        fh.close()
    except OSError as exc:
        fh.close()
        staged.discard()
        raise _write_error(path, exc) from None
    except BaseException:
        fh.close()
        staged.discard()
        raise
    commit(staged)


def write_text(path, text: str) -> Path:
    """Write a text file atomically (UTF-8)."""
    path = Path(path)
    commit(stage(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8")))
    return path


def jsonable(value):
    """JSON-ready copy: numpy scalars and arrays to Python, non-finite floats to None,
    objects with `to_dict()` (Effect, ValveParameters) to their dicts."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if hasattr(value, "to_dict") and callable(value.to_dict):
        return jsonable(value.to_dict())
    if hasattr(value, "tolist") and callable(value.tolist):      # numpy arrays and scalars
        return jsonable(value.tolist())
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def write_json(path, data, indent: int = 2) -> Path:
    """Write JSON atomically (numpy values converted, NaN and inf as null)."""
    return write_text(path, json.dumps(jsonable(data), indent=indent) + "\n")


def save_figure(fig, path, **savefig_kwargs) -> Path:
    """`fig.savefig` atomically; the format follows the target's suffix."""
    path = Path(path)
    fmt = path.suffix[1:].lower() or "png"
    commit(stage(path, lambda tmp: fig.savefig(tmp, format=fmt, **savefig_kwargs)))
    return path


def _probe(folder: Path) -> None:
    """Create and remove a file in `folder`: the only test that also binds root."""
    probe = folder / f".valve2d-probe-{os.getpid()}-{secrets.token_hex(4)}"
    fd = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
    os.close(fd)
    os.unlink(probe)


def check_output_file(path, what: str = "output") -> Path:
    """Refuse, before any work, an output file that could not be written:
    its folder missing, not a folder or not accepting a new file, the path a
    folder, or an existing file without write permission."""
    path = Path(path)
    folder = path.parent
    if path.name in ("", ".", ".."):
        raise Valve2dError(f"{what} {path}: not a file name")
    if not folder.exists():
        raise Valve2dError(f"{what} {path}: folder {folder} does not exist")
    if not folder.is_dir():
        raise Valve2dError(f"{what} {path}: {folder} is not a folder")
    if path.is_dir():
        raise Valve2dError(f"{what} {path}: it is a folder")
    if path.exists() and not os.stat(path).st_mode & 0o222:
        raise Valve2dError(f"{what} {path}: the existing file is read-only (not replaced)")
    try:
        _probe(folder)
    except OSError as exc:
        raise Valve2dError(f"{what} {path}: folder {folder} is not writable ({exc.strerror})") from None
    return path


def prepare_output_dir(path, what: str = "output folder") -> Path:
    """Create an output folder (and its parents) if missing and make sure a new
    file can be written in it; before any work."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise Valve2dError(f"{what} {out}: exists and is not a folder") from None
    except OSError as exc:
        raise Valve2dError(f"{what} {out}: cannot create it ({exc.strerror})") from None
    try:
        _probe(out)
    except OSError as exc:
        raise Valve2dError(f"{what} {out}: not writable ({exc.strerror})") from None
    return out
