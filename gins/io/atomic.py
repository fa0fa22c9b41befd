"""Atomic outputs: write to a temporary sibling, then rename over the target.

A run killed mid-write (SIGKILL, power loss) leaves the target as it was: the
previous complete version, or nothing. Temporaries are named
``.<name>.<host>-<pid>.<random>.tmp``; the next write of the same target removes
those of processes of this host that no longer run, so they do not collect. A
folder being replaced is first moved to ``.<name>.<host>-<pid>.old``; if a run
dies between the two renames, the next one puts the old folder back first. One of
this process's own id that it did not make is a dead run's: a container restarted
after a kill runs again as the same process id (PID 1) on the same host name.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from gins.errors import InputError


def check_not_input(output: str | os.PathLike, inputs: Iterable[str | os.PathLike]) -> None:
    """Refuse an output path that is (or contains, or lies inside) one of the inputs."""
    out = Path(output).resolve()
    for i in inputs:
        src = Path(i).resolve()
        if out == src or src.is_relative_to(out) or (_is_dir(src) and out.is_relative_to(src)):
            raise InputError(f"output {output} would overwrite the input {i}; choose another path")


def check_file_output(output: str | os.PathLike) -> None:
    """Refuse an output file path that names a folder (found before any work, not at the final
    rename, where the error would name the temporary beside it)."""
    if _is_dir(Path(output)):
        raise InputError(f"output {output} is a folder; give a file path")


def _is_dir(p: Path) -> bool:
    """``p.is_dir()``, False for a name the system refuses (too long: an OSError from pathlib)."""
    try:
        return p.is_dir()
    except OSError:
        return False


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", socket.gethostname())[:40] or "host"


def _tag() -> str:
    return f"{_host()}-{os.getpid()}"


_MINE: set[str] = set()   # the temporaries this process made and has not finished with (absolute paths)


@contextlib.contextmanager
def _mine(p: Path) -> Iterator[Path]:
    _MINE.add(str(p.absolute()))
    try:
        yield p
    finally:
        _MINE.discard(str(p.absolute()))


def _stale(sib: Path, pid: int) -> bool:
    """A temporary of process ``pid`` of this host whose run is over."""
    if pid == os.getpid():
        return str(sib.absolute()) not in _MINE
    return not _alive(pid)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def clean_stale(path: str | os.PathLike) -> None:
    """Remove the temporaries that dead runs of this host left beside ``path``; put back a
    folder that a dead run had moved aside and not yet replaced."""
    path = Path(path)
    if not path.parent.is_dir():
        return
    pat = re.compile(rf"^\.{re.escape(path.name)}\.{re.escape(_host())}-(\d+)\.(?:[^.]+\.tmp|old)$")
    for sib in path.parent.iterdir():
        m = pat.match(sib.name)
        if not m or not _stale(sib, int(m.group(1))):
            continue
        if sib.name.endswith(".old") and not path.exists():
            os.replace(sib, path)  # the previous complete version
        else:
            _remove(sib)


def fsync_dir(d: Path) -> None:
    """Flush a folder's entries (a rename into it) to disk; nothing where the platform cannot."""
    with contextlib.suppress(OSError):
        fd = os.open(d, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "wb") -> Iterator:
    """Open a temporary file beside ``path``; on success it replaces ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{_tag()}.", suffix=".tmp", dir=path.parent)
    _MINE.add(str(Path(tmp).absolute()))
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    finally:
        _MINE.discard(str(Path(tmp).absolute()))


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary folder beside ``path``; on success it takes the place of ``path``.

    An existing folder at ``path`` is replaced only once the new one is complete.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"output {path} exists and is not a folder")
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.{_tag()}.", suffix=".tmp", dir=path.parent))
    _MINE.add(str(tmp.absolute()))
    try:
        yield tmp
        for f in tmp.iterdir():
            if f.is_file():
                with open(f, "rb") as fh:
                    os.fsync(fh.fileno())
        os.chmod(tmp, 0o777 & ~_umask())
        if path.exists():
            old = path.with_name(f".{path.name}.{_tag()}.old")
            with _mine(old):
                os.replace(path, old)
                os.replace(tmp, path)
                _remove(old)   # (a link moved aside is unlinked: rmtree refuses a link)
        else:
            os.replace(tmp, path)
        fsync_dir(path.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        _MINE.discard(str(tmp.absolute()))


@contextlib.contextmanager
def scratch_dir(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary folder beside ``path`` for the scratch files of a run that writes ``path``
    (removed on exit; one that a dead run left is removed by the next write of ``path``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.{_tag()}.", suffix=".tmp", dir=path.parent))
    try:
        with _mine(tmp):
            yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
