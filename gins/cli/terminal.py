"""What the commands print for a person: tables and progress bars (``rich``).

On a terminal, tables are drawn with box characters and the header in bold, and long steps show a
progress bar with the rate and the time left; when stdout/stderr is not a terminal (a pipe, a
file, CI), tables are plain ASCII and progress is one line per step with its duration; with ``-q``
there is no progress at all. Machine-readable output is each command's ``--json``.
"""

from __future__ import annotations

import io
import logging
import sys
import time
from collections.abc import Sequence

WIDTH = 200   # characters: a table wider than the terminal wraps rather than being cut


def quiet() -> bool:
    """``-q`` given: no progress."""
    return logging.getLogger("gins").level >= logging.ERROR


def table(title: str, header: Sequence[str], rows: Sequence[Sequence[str]], styled: bool | None = None) -> str:
    """A table as text: the first column left-aligned, the others right-aligned (numbers).

    ``styled`` (default: stdout is a terminal) draws it with box characters and a bold header;
    otherwise it is plain ASCII, which survives any pipe or log file."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    styled = sys.stdout.isatty() if styled is None else styled
    t = Table(box=box.ROUNDED if styled else box.ASCII, header_style="bold" if styled else "", show_edge=True)
    for i, h in enumerate(header):
        t.add_column(str(h), justify="left" if i == 0 else "right", no_wrap=True)
    for r in rows:
        t.add_row(*(str(c) for c in r))
    buf = io.StringIO()
    Console(file=buf, force_terminal=styled, color_system="standard" if styled else None, width=WIDTH,
            highlight=False, emoji=False, markup=False).print(t)
    return f"{title}\n{buf.getvalue().rstrip()}" if title else buf.getvalue().rstrip()


class Progress:
    """Progress over the steps of a command, on stderr.

    ``step(what, total)`` starts a step (``total`` units of work, or None when unknown);
    ``advance(n)`` or ``update(done)`` moves it; ``done()`` ends it. On a terminal a bar with the
    rate and the time left (rich); otherwise one line per step over a second, with its duration;
    nothing with ``-q``."""

    def __init__(self, enabled: bool | None = None):
        self.enabled = (not quiet()) if enabled is None else enabled
        self.live = self.enabled and sys.stderr.isatty()
        self._bar = None
        self._task = None
        self.t0 = 0.0
        self.what = ""

    def step(self, what: str, total: float | None = None) -> Progress:
        self.done()
        self.t0 = time.perf_counter()
        self.what = what
        if self.live:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                TaskProgressColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(),
                                     MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("left"),
                                     TimeRemainingColumn(), console=Console(file=sys.stderr), transient=False)
            self._bar.start()
            self._task = self._bar.add_task(what, total=total)
        return self

    def advance(self, n: float = 1.0) -> None:
        if self._bar is not None:
            self._bar.advance(self._task, n)

    def update(self, done: float, total: float | None = None) -> None:
        if self._bar is not None:
            self._bar.update(self._task, completed=done, **({"total": total} if total is not None else {}))

    def done(self) -> None:
        if self._bar is not None:
            t = self._bar.tasks[0]
            if t.total is not None:
                self._bar.update(self._task, completed=t.total)
            self._bar.stop()
            self._bar = None
        elif self.enabled and self.what and time.perf_counter() - self.t0 > 1.0:
            print(f"{self.what}: done in {time.perf_counter() - self.t0:.1f} s", file=sys.stderr, flush=True)
        self.what = ""

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
