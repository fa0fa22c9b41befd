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


PLAIN_EVERY_S = 10.0   # not a terminal: a line on a long step's progress at most this often
_LIVE: set = set()      # the bars on screen: stopped by stop_live() when a command ends on an error


def stop_live() -> None:
    """Stop every bar still drawn (a command that failed mid-step), so the error line follows it."""
    for p in list(_LIVE):
        p.__exit__()


def _columns():
    """The bar's columns after the description: the bar, the count, the rate, the time left."""
    from rich.progress import BarColumn, ProgressColumn, TimeRemainingColumn
    from rich.text import Text

    class Count(ProgressColumn):
        """``37%``, or ``3/8 inputs`` in the step's own unit."""

        def render(self, task) -> Text:
            unit = task.fields.get("unit", "")
            if unit == "%" or task.total is None:
                return Text(f"{task.percentage:>3.0f}%" if task.total else "", style="progress.percentage")
            return Text(f"{task.completed:.0f}/{task.total:.0f} {unit}", style="progress.percentage")

    class Rate(ProgressColumn):
        """The rate in the step's unit per second."""

        def render(self, task) -> Text:
            speed = task.finished_speed or task.speed
            unit = task.fields.get("unit", "")
            if task.total is None:
                return Text("")
            return Text("-" if speed is None else f"{speed:.3g} {unit}/s", style="progress.data.speed")

    class Eta(ProgressColumn):
        """``eta 0:00:12``: the time left (nothing for a step of unknown length)."""

        def __init__(self):
            super().__init__()
            self.left = TimeRemainingColumn()

        def render(self, task) -> Text:
            if task.total is None:
                return Text("")
            return Text("eta ") + self.left.render(task)

    return BarColumn(bar_width=24), Count(), Rate(), Eta()


class Progress:
    """Progress over the steps of a command, on stderr.

    ``step(what, total, unit)`` starts a step (``total`` units of work, or None when unknown);
    ``advance(n)``, ``update(done)`` or ``fraction(f)`` (a library's callback: the fraction done, 0-1)
    move it; ``note(text)`` prints a line of its own; ``done()`` ends it. On a terminal a bar with
    the rate and the time left (rich); otherwise plain lines: a long step's progress at most every
    ``every_s`` seconds and, at its end, its duration when it took over a second; nothing with ``-q``."""

    def __init__(self, enabled: bool | None = None, stream=None, every_s: float = PLAIN_EVERY_S):
        self.stream = sys.stderr if stream is None else stream
        self.enabled = (not quiet()) if enabled is None else enabled
        self.live = self.enabled and self.stream.isatty()
        self.every_s = every_s
        self._bar = None
        self._task = None
        self.t0 = self.last = 0.0
        self.what = ""
        self.total: float | None = None
        self.unit = ""
        self.done_units = 0.0
        self.text: str | None = None      # a description given by update(); the plain line says it
        self.pending = False             # the plain line has news not printed yet

    def step(self, what: str, total: float | None = None, unit: str = "%") -> Progress:
        self.done()
        self.t0 = self.last = time.perf_counter()
        self.what, self.total, self.unit, self.done_units, self.text = what, total, unit, 0.0, None
        if self.live:
            from rich.console import Console
            from rich.progress import Progress as RichProgress
            from rich.progress import TextColumn

            self._bar = RichProgress(TextColumn("{task.description}"), *_columns(),
                                     console=Console(file=self.stream), transient=False)
            self._bar.start()
            _LIVE.add(self)
            self._task = self._bar.add_task(what, total=total, unit=unit)
        return self

    def advance(self, n: float = 1.0) -> None:
        self.update(self.done_units + n)

    def fraction(self, f: float) -> None:
        """A library's progress callback: ``f`` of the step done (0-1), on a step of total 100 (%)."""
        self.update(max(0.0, min(1.0, float(f))) * (self.total or 100.0))

    def update(self, done: float, total: float | None = None, text: str | None = None) -> None:
        """``done`` units of the step (of ``total``, when it changes); ``text`` replaces its description."""
        self.done_units = float(done)
        if total is not None:
            self.total = total
        if text is not None:
            self.text = text
        if self._bar is not None:
            self._bar.update(self._task, completed=done, **({"total": total} if total is not None else {}),
                             **({"description": f"{self.what}: {text}"} if text is not None else {}))
        elif self.enabled and self.what:
            self.pending = True
            now = time.perf_counter()
            if now - self.last >= self.every_s:
                self._plain()
                self.last = now

    def note(self, text: str) -> None:
        """A line of its own (a failure, a finding): above the bar on a terminal."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.console.print(text, markup=False, highlight=False)
        else:
            print(text, file=self.stream, flush=True)

    def _plain(self) -> None:
        if self.unit == "%":
            line = f"{self.what}: {self.done_units:.0f}%"
        else:
            line = f"{self.what}: {self.done_units:.0f}{f'/{self.total:.0f}' if self.total else ''} {self.unit}"
        if self.text is not None:
            line += f": {self.text}"
        elif self.total and 0 < self.done_units < self.total:
            rate = self.done_units / max(time.perf_counter() - self.t0, 1e-9)
            line += f" ({rate:.3g} {self.unit}/s, about {(self.total - self.done_units) / rate:.0f} s left)"
        print(line, file=self.stream, flush=True)
        self.pending = False

    def done(self, final: bool = False) -> None:
        """End the step; off a terminal, a count's last state is said when it took over a second, has
        a description, or ``final``."""
        if self._bar is not None:
            t = self._bar.tasks[0]
            if t.total is not None and self.unit == "%":   # a count stays what it counted
                self._bar.update(self._task, completed=t.total)
            self._bar.stop()
            self._bar = None
            _LIVE.discard(self)
        elif self.enabled and self.what:
            said = final or self.text is not None or time.perf_counter() - self.t0 > 1.0
            if self.unit != "%" and self.pending and said:
                self._plain()   # a count's last state (batch: the final counts)
            elif self.unit == "%" and time.perf_counter() - self.t0 > 1.0:
                print(f"{self.what}: done in {time.perf_counter() - self.t0:.1f} s", file=self.stream, flush=True)
        self.what, self.text, self.pending = "", None, False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
        _LIVE.discard(self)
        self.what = ""
