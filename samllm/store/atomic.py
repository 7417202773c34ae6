"""Write-to-temporary-then-rename helpers, so a failure or Ctrl-C never leaves a half-written output."""

from __future__ import annotations

import errno
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def _prefix(path: Path) -> str:
    """Temporary names carry the writer's pid, so a later run can tell a dead writer's leftovers."""
    return f".{path.name}.{os.getpid()}."


def remove_stale(path: Path) -> int:
    """Remove leftovers (`.NAME.<pid>.*.tmp`) of writers of `path` that are no longer running (a SIGKILLed
    run cannot clean up after itself). Returns how many were removed."""
    path = Path(path)
    removed = 0
    if not path.parent.is_dir():
        return 0
    for p in path.parent.glob(f".{glob_escape(path.name)}.*.tmp"):
        parts = p.name[len(path.name) + 2 :].split(".")
        if not parts or not parts[0].isdigit() or _alive(int(parts[0])):
            continue
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        removed += 1
    return removed


def glob_escape(name: str) -> str:
    return "".join(f"[{c}]" if c in "*?[" else c for c in name)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM until the block ends (main thread): a commit made of several renames then
    cannot be cut in the middle; a signal that arrives meanwhile is raised again right after the block, to
    the handler that was in place (so the run is still interrupted, with its outputs complete).

    Python-level handlers, not the signal mask: a process-directed signal may be delivered to any thread
    that does not block it (Arrow's and torch's pools), and Python runs the handler in the main thread.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def hold(signum: int, frame: object) -> None:
        pending.append(signum)

    previous = {s: signal.signal(s, hold) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if pending:
            signal.raise_signal(pending[0])


@contextmanager
def atomic_file(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it is renamed to `path`, on error removed.

    Raises:
        SamllmError: `path` is a device, FIFO or socket (the rename would replace it with a file).
    """
    from samllm.store.paths import refuse_special

    path = Path(path)
    refuse_special(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(path)
    fd, tmp = tempfile.mkstemp(prefix=_prefix(path), suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes it private; outputs get the usual permissions
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException as exc:
        tmp_path.unlink(missing_ok=True)
        _name_the_output(exc, path)
        raise


#: Write errors that a full or limited disk gives; raised by write() they carry no file name.
_WRITE_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT}


def _name_the_output(exc: BaseException, path: Path) -> None:
    """A disk-full (or file-too-big, quota) error raised while writing `path` names it: write() errors carry
    no file name, so the message said only 'no space left on device' (or blamed the input)."""
    if isinstance(exc, OSError) and exc.errno in _WRITE_ERRNOS and exc.filename is None:
        exc.filename = str(path)


@contextmanager
def atomic_dir(path: Path) -> Iterator[Path]:
    """Yield a temporary folder beside `path`; on success it replaces `path` (an old one is removed)."""
    from samllm.store.paths import refuse_special

    path = Path(path)
    refuse_special(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(path)
    tmp = Path(tempfile.mkdtemp(prefix=_prefix(path), suffix=".tmp", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        with (
            signals_deferred()
        ):  # the swap is two renames: an interrupt between them would lose the old folder
            if path.exists():
                old = Path(tempfile.mkdtemp(prefix=_prefix(path), suffix=".tmp", dir=path.parent))
                old.rmdir()
                os.replace(path, old)
                try:
                    os.replace(tmp, path)
                except BaseException:
                    os.replace(old, path)  # put the previous result back
                    raise
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, path)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        _name_the_output(exc, path)
        raise
