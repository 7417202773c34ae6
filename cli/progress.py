"""A stderr progress bar for work whose total is known only once it has started (replay, predict)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

import click


@contextmanager
def counting_bar(label: str, eta: bool = False) -> Iterator[Callable[[int, int], None]]:
    """Yields `progress(n_done_since_last_call, total)`, the callback `samllm.replay.replay` and
    `samllm.predictors.run.run_predict` call after each batch."""
    with click.progressbar(length=1, label=label, file=click.get_text_stream("stderr"), show_pos=True,
                           show_eta=eta) as bar:  # fmt: skip
        def progress(n: int, total: int) -> None:
            bar.length = max(total, 1)  # known once the work is listed
            bar.update(n)

        yield progress
