"""Progress of long commands, readable on a terminal and in a log file.

On a terminal, a rich bar (description, bar, done/total, the command's counters, elapsed time,
ETA). Anywhere else (stderr redirected to a file, a batch job's log), one plain line on stderr at
least every ``interval`` seconds (10 by default) and at every stage change and at the end::

    qdgset generate: objects 3/12 · trials 5,123 · robust 412 · failed 0 · elapsed 1m05s · ETA 3m15s

A background thread writes those lines, so they keep coming while the caller is busy in a long
simulation call. The module depends on nothing else in qdgset: every layer may use it.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

#: Seconds between two plain progress lines when stderr is not a terminal
#: (``QDGSET_PROGRESS_INTERVAL`` overrides it, e.g. for a quieter log).
DEFAULT_INTERVAL_S = 10.0


def _default_interval() -> float:
    import os

    try:
        v = float(os.environ.get("QDGSET_PROGRESS_INTERVAL", DEFAULT_INTERVAL_S))
    except ValueError:
        return DEFAULT_INTERVAL_S
    return v if v > 0 else DEFAULT_INTERVAL_S


def format_duration(s: float | None) -> str:
    """``42s``, ``3m05s``, ``1h02m``; ``?`` when unknown."""
    if s is None or s != s or s in (float("inf"), float("-inf")) or s < 0:
        return "?"
    s = int(round(s))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.2g}"
    return str(v)


class Progress:
    """A context manager showing the progress of one command.

    ``update(completed=, total=, stage=, eta_s=, **fields)`` records the state (cheap: call it as
    often as you like); ``fields`` are shown in the order first given (``trials=``, ``robust=``).
    ``log(message)`` prints a message line. ``enabled=False`` shows nothing but messages;
    ``quiet=True`` shows nothing at all. ``tty`` forces the bar (True) or plain lines (False);
    by default the bar is used when ``stream`` is a terminal. ``poll()``, where given, returns
    live values for :meth:`update` (e.g. a search's trial counter) and is called before each line
    or bar refresh, from the display thread.
    """

    def __init__(
        self,
        command: str,
        *,
        stage: str = "",
        total: float | None = None,
        unit: str = "",
        enabled: bool = True,
        quiet: bool = False,
        interval: float | None = None,
        stream: TextIO | None = None,
        tty: bool | None = None,
        clock: Callable[[], float] = time.monotonic,
        poll: Callable[[], dict] | None = None,
    ) -> None:
        self.command = command
        self.stage = stage
        self.total = total
        self.completed: float = 0
        self.unit = unit
        self.fields: dict[str, Any] = {}
        self.eta_s: float | None = None
        self.quiet = quiet
        self.enabled = enabled and not quiet
        self.interval = float(interval) if interval is not None else _default_interval()
        self.stream = stream if stream is not None else sys.stderr
        self.tty = (getattr(self.stream, "isatty", lambda: False)() if tty is None else bool(tty)) and self.enabled
        self._clock = clock
        self._poll = poll
        self._t0 = clock()
        self._stage_t0 = self._t0
        self._stage_done0: float = 0
        self._last_line = -1e18
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._bar = None
        self._task = None
        self.lines_written = 0

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "Progress":
        self._t0 = self._stage_t0 = self._clock()
        if not self.enabled:
            return self
        if self.tty:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress as RichProgress, TextColumn, TimeElapsedColumn

            self._bar = RichProgress(
                TextColumn("[bold]{task.description}"),
                BarColumn(bar_width=16),
                MofNCompleteColumn(),
                TextColumn("{task.fields[text]}"),
                TimeElapsedColumn(),
                TextColumn("ETA {task.fields[eta]}"),
                console=Console(file=self.stream),
                transient=False,
            )
            self._bar.__enter__()
            self._task = self._bar.add_task(self._description(), total=self.total, text="", eta="?")
        self._thread = threading.Thread(target=self._ticker, name=f"{self.command}-progress", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._polled()
        if self._bar is not None:
            self._refresh_bar()
            self._bar.__exit__(*exc)
            self._bar = None
        elif self.enabled and exc[0] is None:
            self._write_line(final=True)

    # ------------------------------------------------------------------ state
    def update(self, *, completed: float | None = None, total: float | None = None, stage: str | None = None,
               eta_s: float | None = None, **fields: Any) -> None:
        with self._lock:
            new_stage = stage is not None and stage != self.stage
            if new_stage:
                self.stage = stage
                self._stage_t0 = self._clock()
                self._stage_done0 = completed if completed is not None else 0
            if completed is not None:
                self.completed = completed
            if total is not None:
                self.total = total
            self.eta_s = eta_s
            self.fields.update(fields)
        if self._bar is not None:
            self._refresh_bar()
        elif new_stage and self.enabled and not self.tty:
            self._write_line()

    def log(self, message: str) -> None:
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.console.print(message, highlight=False, markup=False)
        else:
            print(message, file=self.stream, flush=True)

    # ------------------------------------------------------------------ rendering
    def elapsed(self) -> float:
        return self._clock() - self._t0

    def eta(self) -> float | None:
        """Seconds left: the caller's estimate, else the stage's rate of completion so far."""
        if self.eta_s is not None:
            return self.eta_s
        if not self.total:
            return None
        done = self.completed - self._stage_done0
        left = self.total - self.completed
        if left <= 0:
            return 0.0
        if done <= 0:
            return None
        return (self._clock() - self._stage_t0) * left / done

    def _description(self) -> str:
        return f"{self.command} {self.stage}".strip()

    def _field_text(self) -> str:
        return " · ".join(f"{k.replace('_', ' ')} {_fmt(v)}" for k, v in self.fields.items() if v is not None)

    def line(self) -> str:
        """The plain progress line (what goes to a log)."""
        with self._lock:
            head = f"{self.command}:" + (f" {self.stage}" if self.stage else "")
            if self.total:
                head += f" {_fmt(int(self.completed))}/{_fmt(int(self.total))}"
            elif self.completed:
                head += f" {_fmt(int(self.completed))}"
            if self.unit:
                head += f" {self.unit}"
            parts = [head]
            ft = self._field_text()
            if ft:
                parts.append(ft)
            parts.append(f"elapsed {format_duration(self.elapsed())}")
            parts.append(f"ETA {format_duration(self.eta())}")
            return " · ".join(parts)

    def _write_line(self, final: bool = False) -> None:
        with self._lock:
            text = self.line()
            self._last_line = self._clock()
        try:
            print(text + (" · done" if final else ""), file=self.stream, flush=True)
            self.lines_written += 1
        except (OSError, ValueError):  # a closed stream must not break the command
            pass

    def _polled(self) -> None:
        """Fold in the live counters of ``poll()`` (read from the ticker thread; never raises)."""
        if self._poll is None:
            return
        try:
            values = dict(self._poll() or {})
        except Exception:  # noqa: BLE001 - a display must not break the command
            return
        self.update(**values)

    def _ticker(self) -> None:
        step = 0.5 if self.tty else min(1.0, self.interval / 4)
        while not self._stop.wait(step):
            if self.tty:
                self._polled()
                self._refresh_bar()
            elif self._clock() - self._last_line >= self.interval:
                self._polled()
                self._write_line()

    def _refresh_bar(self) -> None:
        if self._bar is None:
            return
        with self._lock:
            self._bar.update(self._task, description=self._description(), completed=self.completed, total=self.total,
                             text=self._field_text(), eta=format_duration(self.eta()))
