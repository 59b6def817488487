"""Progress with an ETA for long work: a rich bar on a terminal, periodic plain lines otherwise.

Under `ray job submit` (or any redirect) stdout is a log, where a redrawn bar is noise; there the
same calls print one line every `every_s` seconds and a final line, so a job never sits silent.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from typing import Any, TextIO


def _fmt_value(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _fmt_postfix(postfix: dict[str, Any]) -> str:
    return " ".join(f"{k}={_fmt_value(v)}" for k, v in postfix.items())


def _fmt_seconds(s: float) -> str:
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}"


class _Bar:
    """What `progress` yields: `advance(n, **postfix)` moves it by `n` and shows `postfix`."""

    def __init__(
        self,
        total: float | None,
        desc: str,
        stream: TextIO,
        every_s: float,
        rich_bar: Any = None,
        start: float = 0,
    ):
        self.total = total
        self.desc = desc
        self.completed = self._start_completed = float(start)
        self.postfix: dict[str, Any] = {}
        self._stream = stream
        self._every_s = every_s
        self._rich = rich_bar
        self._start = time.monotonic()
        self._last_line = self._start

    def advance(self, n: float = 1, **postfix: Any) -> None:
        self.completed += n
        if postfix:
            self.postfix.update(postfix)
        if self._rich is not None:
            progress, task = self._rich
            progress.update(task, advance=n, postfix=_fmt_postfix(self.postfix))
            return
        now = time.monotonic()
        if now - self._last_line >= self._every_s:
            self._last_line = now
            self._print_line()

    def line(self) -> str:
        """The plain status line: `desc: done/total (pct) elapsed eta | postfix`."""
        elapsed = time.monotonic() - self._start
        done = f"{self.completed:g}"
        if self.total:
            frac = min(self.completed / self.total, 1.0)
            done += f"/{self.total:g} ({100 * frac:.0f}%)"
        text = f"{self.desc}: {done} elapsed {_fmt_seconds(elapsed)}"
        if self.total and 0 < self.completed < self.total:
            rate = (self.completed - self._start_completed) / max(elapsed, 1e-9)
            if rate > 0:
                text += f" eta {_fmt_seconds((self.total - self.completed) / rate)}"
        if self.postfix:
            text += " | " + _fmt_postfix(self.postfix)
        return text

    def _print_line(self) -> None:
        print(self.line(), file=self._stream, flush=True)


@contextlib.contextmanager
def progress(
    total: float | None,
    desc: str,
    *,
    every_s: float = 10.0,
    plain: bool | None = None,
    stream: TextIO | None = None,
    start: float = 0,
) -> Iterator[_Bar]:
    """`with progress(total, desc) as bar: bar.advance(n, loss=...)`.

    `plain=None` picks the rich bar only when `stream` (default stdout) is a terminal;
    `total=None` means unknown length (no ETA); `start` is work already done (a resumed run),
    which counts towards the total but not towards the rate behind the ETA.
    """
    stream = stream if stream is not None else sys.stdout
    if plain is None:
        plain = not (hasattr(stream, "isatty") and stream.isatty())
    if plain:
        bar = _Bar(total, desc, stream, every_s, start=start)
        bar._print_line()
        yield bar
        bar._print_line()
        return

    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = [
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        TextColumn("{task.fields[postfix]}"),
    ]
    with Progress(*columns, console=Console(file=stream), transient=False) as rp:
        task = rp.add_task(desc, total=total, completed=start, postfix="")
        yield _Bar(total, desc, stream, every_s, rich_bar=(rp, task), start=start)
