"""Evenly spaced subsets of samples: the one meaning of "at most N of them" wherever samples are cut short."""

from __future__ import annotations

import numpy as np


def evenly_spaced(n: int, limit: int | None) -> np.ndarray:
    """Indices of at most `limit` of `n` items, evenly spaced from the first to the last (all of them without
    a limit): the one meaning of `--limit` in predict, replay and demo, so the same limit picks the same
    samples for every predictor, and of the validation rows a fine-tuning run scores."""
    if limit is None or limit >= n:
        return np.arange(n, dtype=np.int64)
    return np.unique(np.linspace(0, n - 1, max(int(limit), 1)).round().astype(np.int64))
