"""Progress on stderr that works on a terminal and in CI logs alike, built on tqdm.

tqdm rather than rich: transformers and huggingface_hub already draw their bars with tqdm (so one library
covers every bar a samllm run can show, and one switch silences theirs), `samllm finetune` already used it,
and it is a single small pure-Python package; rich would be a second, larger dependency for the same bars.

On a terminal the bar redraws in place. Off a terminal (a pipe, a CI log file) an in-place bar shows only
its label, so there the bar prints one whole line every `SAMLLM_PROGRESS_INTERVAL` seconds (default 15)
with done/total, percentage, rate (``2.5 predictions/s``, or ``3.2 s/prediction`` when slower than one a
second) and ETA, plus a last line when the work ends. A ticker thread keeps the lines coming while one
long batch (an LLM generating for minutes) reports nothing. `set_quiet(True)` (`samllm -q`) hides them.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import IO, Any, TypeVar

from tqdm import tqdm

T = TypeVar("T")

INTERVAL_ENV = "SAMLLM_PROGRESS_INTERVAL"
DEFAULT_INTERVAL_S = 15.0
#: The line printed off a terminal: no bar characters, which are noise in a log.
LOG_FORMAT = (
    "{desc}: {n_fmt}/{total_fmt} {percentage_text}[elapsed {elapsed}, ETA {remaining}, {rate_text}{postfix}]"
)

_quiet = False


def set_quiet(quiet: bool) -> None:
    """Hide (True) or show (False) every samllm progress bar in this process (`samllm -q`)."""
    global _quiet
    _quiet = bool(quiet)


def is_quiet() -> bool:
    return _quiet


def interval_s() -> float:
    """Seconds between progress lines off a terminal: $SAMLLM_PROGRESS_INTERVAL, else 15 (0 = every
    update)."""
    raw = os.environ.get(INTERVAL_ENV)
    if raw is None or raw.strip() == "":
        return DEFAULT_INTERVAL_S
    try:
        value = float(raw)
    except ValueError:
        return DEFAULT_INTERVAL_S
    return value if value >= 0 and value == value else DEFAULT_INTERVAL_S


def _is_tty(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class _LineWriter:
    """A file for tqdm that turns its in-place redraws ('\\r' + text + padding) into whole log lines."""

    def __init__(self, stream: IO[str]):
        self.stream = stream
        self.last = ""

    def write(self, s: str) -> int:
        text = s.replace("\r", "").rstrip()
        if text and text != self.last:  # tqdm repeats the last state on close; print it once
            self.stream.write(text + "\n")
            self.last = text
        return len(s)

    def flush(self) -> None:
        try:
            self.stream.flush()
        except (AttributeError, ValueError):
            pass


class Progress(tqdm):
    """tqdm that prints log lines off a terminal (see the module docstring); use `progress_bar` to make
    one."""

    def __init__(
        self, *args: Any, log_mode: bool = False, interval: float = DEFAULT_INTERVAL_S, **kwargs: Any
    ):
        self._log_mode = log_mode
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None
        self._t_done: float | None = None
        super().__init__(*args, **kwargs)
        if log_mode and interval > 0 and not self.disable:
            # A batch can take minutes: print a line every `interval` s even when nothing was updated.
            self._ticker = threading.Thread(
                target=self._tick, args=(interval,), daemon=True, name="samllm-progress"
            )
            self._ticker.start()

    @property
    def format_dict(self) -> dict[str, Any]:
        d = super().format_dict
        if self._log_mode:
            total = d.get("total")
            d["percentage_text"] = f"({100 * d['n'] / total:.0f} %) " if total else ""
            n = d["n"] - d.get("initial", 0)
            # The rate of the work done, up to its last step (not diluted by the time spent after it).
            busy = (self._t_done - self.start_t) if self._t_done is not None else d["elapsed"]
            d["rate_text"] = rate_text(n, busy, self.unit) if n > 0 else f"? {self.unit}s/s"
        return d

    def update(self, n: float | None = 1) -> bool | None:
        if n and not self.disable:
            self._t_done = self._time()
        return super().update(n)

    def reset(self, total: float | None = None) -> None:
        self._t_done = None
        super().reset(total=total)

    def _tick(self, interval: float) -> None:
        wait = interval
        while not self._stop.wait(wait):
            if self.disable:
                return
            since = self._time() - float(getattr(self, "last_print_t", 0.0))
            if since >= interval * 0.99:  # nothing printed by an update for a whole interval
                self.refresh()
                self.last_print_t = self._time()
                since = 0.0
            wait = max(interval - since, 0.05)

    def close(self) -> None:
        self._stop.set()
        super().close()


def progress_bar(
    desc: str,
    total: int | None = None,
    unit: str = "it",
    file: IO[str] | None = None,
    interval: float | None = None,
    disable: bool | None = None,
    initial: int = 0,
) -> Progress:
    """A progress bar on `file` (default stderr): a bar on a terminal, timed log lines elsewhere.

    Args:
        desc: the label ("replay (llm)").
        total: number of `unit`s when known (may be set later through `bar.total`).
        unit: singular name of one step ("prediction", "recording"); the rate reads "N units/s", or
            "N s/unit" when slower than one per second.
        file: stream to write to (default: sys.stderr at the time of the call).
        interval: seconds between log lines off a terminal (default: `interval_s()`).
        disable: True hides the bar; default: hidden when `set_quiet(True)` was called.
        initial: steps already done (a resumed run).
    """
    stream = sys.stderr if file is None else file
    log_mode = not _is_tty(stream)
    every = interval_s() if interval is None else interval
    hidden = _quiet if disable is None else disable
    if log_mode:
        return Progress(
            total=total,
            desc=desc,
            unit=unit,
            file=_LineWriter(stream),
            log_mode=True,
            interval=every,
            mininterval=every,
            maxinterval=max(every, 10.0),
            miniters=1,
            bar_format=LOG_FORMAT,
            dynamic_ncols=False,
            ncols=None,
            disable=hidden,
            initial=initial,
            smoothing=0,
        )
    return Progress(
        total=total, desc=desc, unit=unit, file=stream, disable=hidden, initial=initial, dynamic_ncols=True
    )


@contextmanager
def counting_bar(
    desc: str, unit: str = "it", file: IO[str] | None = None
) -> Iterator[Callable[[int, int], None]]:
    """Yields `progress(n_done_since_last_call, total)`, the callback convention of `samllm.replay.replay`
    and `samllm.predictors.run.run_predict` (the total is known only once the work is listed)."""
    bar = progress_bar(desc, total=None, unit=unit, file=file)
    try:

        def progress(n: int, total: int) -> None:
            if bar.total is None and bar.n == 0:
                # The work is listed: rate and ETA count from here, not from loading a model or a file.
                bar.reset(total=max(int(total), 0))
            elif bar.total != total:
                bar.total = max(int(total), 0)
            if n:
                bar.update(n)

        yield progress
    finally:
        bar.close()


def iterate(
    iterable: Iterable[T], desc: str, total: int | None = None, unit: str = "it", file: IO[str] | None = None
) -> Iterator[T]:
    """Yield from `iterable` with a progress bar that advances after each item is consumed."""
    bar = progress_bar(desc, total=total, unit=unit, file=file)
    try:
        for item in iterable:
            yield item
            bar.update(1)
    finally:
        bar.close()


def rate_text(count: int, seconds: float, unit: str = "prediction", plural: str | None = None) -> str:
    """'12.5 predictions/s', or '3.21 s/prediction' when fewer than one per second (never '0.0 .../s').

    Args:
        count: number of units done.
        seconds: wall time they took (s).
    """
    plural = plural or unit + "s"
    if count <= 0 or not seconds > 0:
        return f"n/a {plural}/s" if count <= 0 else f"{count} {plural} in 0 s"
    rate = count / seconds
    if rate >= 1:
        return f"{rate:.1f} {plural}/s"
    return f"{seconds / count:.2f} s/{unit}"
