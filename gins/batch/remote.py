"""Inputs by fsspec URL: a source folder listed, its logs hashed and fetched by URL.

``SRC`` may be an fsspec URL (``s3://bucket/fleet``, ``gs://...``, ``memory://fleet``,
``file:///data/fleet``) instead of a path: the driver lists it and hashes each log through fsspec,
and each worker fetches its own input by URL into a temporary folder of its own before reading it
(the readers of MCAP, Parquet, Seaglider netCDF and Slocum files take local files), so no log goes
through the driver or the scheduler. The outputs are written to a path (a shared POSIX filesystem,
or a ``file://`` URL): they appear complete or not at all by renames, which object stores lack.
"""

from __future__ import annotations

import contextlib
import os
import posixpath
import re
import shutil
import tempfile
from collections.abc import Iterator
from urllib.parse import unquote, urlparse

from gins.errors import InputError

URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


def is_url(s) -> bool:
    """Whether ``s`` is a URL (``protocol://...``) rather than a path."""
    return isinstance(s, str) and URL.match(s) is not None


def _fs(url: str):
    try:
        import fsspec
    except ImportError:
        raise InputError(f"{url}: a URL needs the package fsspec (pip install fsspec)") from None
    try:
        return fsspec.core.url_to_fs(url)
    except (ImportError, ValueError) as exc:
        raise InputError(f"{url}: {exc}") from None


def local_out(out: str) -> str:
    """The output folder's path: a path as given, a ``file://`` URL as its path; any other URL is
    refused (the outputs are published by renames)."""
    if not is_url(out):
        return out
    u = urlparse(out)
    if u.scheme == "file" and u.netloc in ("", "localhost"):
        return unquote(u.path)
    raise InputError(f"{out}: the output folder must be a path or a file:// URL (a shared filesystem): "
                     "outputs are published by atomic renames, which object stores do not have")


def tree(url: str) -> tuple[str, dict[str, list[tuple[str, bool, str]]]]:
    """(the root's URL, {folder URL: [(name, is a folder, URL)] in name order}) of everything under
    ``url``."""
    fs, root = _fs(url)
    root = root.rstrip("/") or "/"
    if not fs.isdir(root):
        raise InputError(f"{url}: no such folder")
    try:
        found = fs.find(root, withdirs=True, detail=True)
    except OSError as exc:
        raise InputError(f"{url}: cannot be listed ({exc})") from None
    children: dict[str, list[tuple[str, bool, str]]] = {}
    for p, info in found.items():
        p = p.rstrip("/")
        if p == root:
            continue
        parent = fs.unstrip_protocol(posixpath.dirname(p))
        children.setdefault(parent, []).append((posixpath.basename(p), info.get("type") == "directory",
                                                fs.unstrip_protocol(p)))
    for v in children.values():
        v.sort()
    return fs.unstrip_protocol(root), children


def open_binary(path: str):
    """A file opened for reading: a local path, or a URL through fsspec."""
    if not is_url(path):
        return open(path, "rb")
    fs, p = _fs(path)
    return fs.open(p, "rb")


def size(path: str) -> int:
    if not is_url(path):
        return os.path.getsize(path)
    fs, p = _fs(path)
    return int(fs.size(p))


def files_in(path: str) -> list[tuple[str, str]]:
    """(name, path or URL) of the files of a folder (not hidden), in name order."""
    if not is_url(path):
        return sorted((e.name, e.path) for e in os.scandir(path) if e.is_file() and not e.name.startswith("."))
    fs, p = _fs(path)
    return sorted((posixpath.basename(i["name"].rstrip("/")), fs.unstrip_protocol(i["name"]))
                  for i in fs.ls(p, detail=True) if i.get("type") == "file"
                  and not posixpath.basename(i["name"]).startswith("."))


@contextlib.contextmanager
def fetched(files: list[str], folder: bool, names: dict[str, str]) -> Iterator[list[str]]:
    """Local copies of an input's files (a ``folder``: one Parquet log folder) while inside; each
    copy's path is put in ``names`` with its URL (to name it in messages). Local paths are given
    back as they are."""
    if not any(is_url(f) for f in files):
        yield list(files)
        return
    tmp = tempfile.mkdtemp(prefix="gins-batch-input-")
    try:
        local = []
        try:
            for f in files:
                fs, p = _fs(f)
                dst = os.path.join(tmp, posixpath.basename(p.rstrip("/")))
                if folder:
                    os.mkdir(dst)
                    for name, url in files_in(f):
                        fs.get(_fs(url)[1], os.path.join(dst, name))
                else:
                    fs.get(p, dst)
                local.append(dst)
                names[dst] = f
        except OSError as exc:
            raise InputError(f"{files[0]}: cannot be fetched ({exc})") from None
        yield local
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def renamed(text: str | None, names: dict[str, str]) -> str | None:
    """``text`` with the local copies' paths written as their URLs."""
    if text is None:
        return None
    for local, url in sorted(names.items(), key=lambda kv: -len(kv[0])):
        text = text.replace(local, url)
    return text
