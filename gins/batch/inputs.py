"""The inputs of a batch: every log under a source folder, its glider and its content hash.

A log is an MCAP file (``*.mcap``), a Parquet log folder (a folder holding ``*.parquet`` files), a
Seaglider dive (``p*.nc``) or a Slocum segment (``*.dbd`` or ``*.sbd``, read with its ``.ebd`` /
``.tbd`` beside it). The glider is the first folder level under the source (``SRC/<glider>/...``);
logs directly in the source belong to a glider named after the source folder itself. The source
may be an fsspec URL (``gins.batch.remote``): its inputs' files are then URLs.
"""

from __future__ import annotations

import hashlib
import os
import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from gins.batch import remote
from gins.errors import InputError

SLOCUM_FLIGHT = (".dbd", ".sbd")
SLOCUM_SCIENCE = {".dbd": ".ebd", ".sbd": ".tbd"}
GLIDER_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
CHUNK = 1 << 20


@dataclass(frozen=True)
class Input:
    """One log of the batch.

    Attributes
    ----------
    rel : its path relative to the source folder, with ``/`` separators (the manifest's key)
    kind : ``seaglider``, ``slocum``, ``mcap`` or ``parquet``
    files : the absolute paths it is read from (a Slocum segment: flight file, then science file)
    folder_glider : the first folder level under the source (the source's own name for a log in it)
    """

    rel: str
    kind: str
    files: tuple[str, ...]
    folder_glider: str

    @property
    def path(self) -> str:
        """The path the log is read by (a file, or a Parquet folder)."""
        return self.files[0]


def _kind(p: Path) -> str | None:
    ext = p.suffix.lower()
    if ext == ".mcap":
        return "mcap"
    if ext == ".nc" and p.name.lower().startswith("p"):
        return "seaglider"
    if ext in SLOCUM_FLIGHT:
        return "slocum"
    return None


def _is_parquet_folder(d: Path) -> bool:
    return any(e.is_file() and e.name.endswith(".parquet") and not e.name.startswith(".") for e in d.iterdir())


def _discover_url(src: str) -> tuple[list[Input], list[str]]:
    """``discover`` for a source given by URL (the same rules, on the listing fsspec gives)."""
    root, children = remote.tree(src)
    root_glider = root.rstrip("/").rsplit("/", 1)[-1]
    inputs: list[Input] = []
    ignored: list[str] = []

    def rel(url: str) -> str:
        return url[len(root.rstrip("/")) + 1:]

    def glider_of(url: str) -> str:
        parts = rel(url).split("/")
        return parts[0] if len(parts) > 1 else root_glider

    def parquet_folder(url: str) -> bool:
        return any(not d and n.endswith(".parquet") and not n.startswith(".") for n, d, _ in children.get(url, []))

    def walk(d: str) -> None:
        entries = children.get(d, [])
        names = {n.lower(): u for n, isdir, u in entries if not isdir}
        for name, isdir, url in entries:
            if name.startswith("."):
                continue
            if isdir:
                if name.startswith("_"):
                    continue
                if parquet_folder(url):
                    inputs.append(Input(rel(url), "parquet", (url,), glider_of(url)))
                else:
                    walk(url)
                continue
            p = Path(name)
            kind = _kind(p)
            if kind is None:
                if p.suffix.lower() not in (".ebd", ".tbd", ".cac"):
                    ignored.append(rel(url))
                continue
            files: tuple[str, ...] = (url,)
            if kind == "slocum":
                sci = p.with_suffix(SLOCUM_SCIENCE[p.suffix.lower()]).name.lower()
                files += (names[sci],) if sci in names else ()
            inputs.append(Input(rel(url), kind, files, glider_of(url)))

    if parquet_folder(root):
        raise InputError(f"{src}: a Parquet log folder; give the folder that holds the gliders' folders")
    walk(root)
    return inputs, ignored


def discover(src: str | os.PathLike) -> tuple[list[Input], list[str]]:
    """Every log under ``src`` (a folder, or an fsspec URL) in path order, and the files passed
    over (relative paths).

    Hidden files and folders (a leading ``.``) and folders whose name starts with ``_`` are not
    looked into; symbolic links are followed (a folder reached twice is read once)."""
    if remote.is_url(src):
        return _discover_url(str(src))
    root = Path(src)
    if not root.is_dir():
        raise InputError(f"{src}: not a folder")
    root_glider = root.resolve().name
    inputs: list[Input] = []
    ignored: list[str] = []
    seen: set[str] = set()

    def rel(p: Path) -> str:
        return p.relative_to(root).as_posix()

    def glider_of(p: Path) -> str:
        parts = p.relative_to(root).parts
        return parts[0] if len(parts) > 1 else root_glider

    def walk(d: Path) -> None:
        real = os.path.realpath(d)
        if real in seen:
            return
        seen.add(real)
        try:
            entries = sorted(d.iterdir(), key=lambda e: e.name)
        except OSError as exc:
            raise InputError(f"{d}: cannot be listed ({exc.strerror})") from None
        for e in entries:
            if e.name.startswith("."):
                continue
            if e.is_dir():
                if e.name.startswith("_"):
                    continue
                if _is_parquet_folder(e):
                    inputs.append(Input(rel(e), "parquet", (str(e.absolute()),), glider_of(e)))
                else:
                    walk(e)
                continue
            kind = _kind(e)
            if kind is None:
                if e.suffix.lower() not in (".ebd", ".tbd", ".cac"):  # read beside their flight file
                    ignored.append(rel(e))
                continue
            files = (str(e.absolute()),)
            if kind == "slocum":
                sci = e.with_suffix(SLOCUM_SCIENCE[e.suffix.lower()])
                if not sci.exists():
                    sci = e.with_suffix(SLOCUM_SCIENCE[e.suffix.lower()].upper())
                files += (str(sci.absolute()),) if sci.exists() else ()
            inputs.append(Input(rel(e), kind, files, glider_of(e)))

    if _is_parquet_folder(root):
        raise InputError(f"{src}: a Parquet log folder; give the folder that holds the gliders' folders")
    walk(root)
    return inputs, ignored


def check_glider_id(glider: str) -> str:
    """The glider id as a partition value, or an ``InputError`` saying what is wrong with it."""
    if not GLIDER_ID.fullmatch(glider):
        raise InputError(f"glider id {glider!r}: must be 1-64 letters, digits, '.', '_' or '-' "
                         "(starting with a letter or digit), to be a partition folder name")
    return glider


def _hash_file(h, path: str) -> None:
    with remote.open_binary(path) as fh:
        while block := fh.read(CHUNK):
            h.update(block)


def _members(inp: Input) -> list[tuple[str, str]]:
    """(name, path) of the files an input's hash covers, in name order."""
    if inp.kind == "parquet":
        return remote.files_in(inp.path)
    return sorted((f.rstrip("/").rsplit("/", 1)[-1], f) for f in inp.files)


def input_sha256(inp: Input) -> str:
    """SHA-256 (hex) of an input's content.

    A single file: the SHA-256 of its bytes (what ``sha256sum`` prints). Several files (a Parquet
    folder's files, a Slocum flight file with its science file): the SHA-256 of, for each file in
    name order, its name in UTF-8, a NUL byte, its size as 8 bytes big-endian, and its bytes.
    """
    members = _members(inp)
    h = hashlib.sha256()
    if inp.kind != "parquet" and len(members) == 1:
        _hash_file(h, members[0][1])
        return h.hexdigest()
    for name, path in members:
        h.update(name.encode() + b"\0" + remote.size(path).to_bytes(8, "big"))
        _hash_file(h, path)
    return h.hexdigest()


def hash_all(inputs: list[Input], threads: int = 2) -> dict[str, str | Exception]:
    """{rel: sha256 hex, or the OSError that stopped reading it} for every input (hashlib releases
    the GIL, so ``threads`` read in parallel)."""

    def one(inp: Input):
        try:
            return inp.rel, input_sha256(inp)
        except OSError as exc:
            return inp.rel, exc

    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        return dict(pool.map(one, inputs))
