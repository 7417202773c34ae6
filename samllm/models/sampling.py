"""Seeded sampling for the decoder's retries: each row's token drawn from a generator seeded by (seed, prompt,
step), so a sampled answer does not depend on how rows were batched."""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np


def row_key(seed: int, ids: Sequence[int]) -> int:
    """A per-row seed from the run's seed and the prompt's tokens (independent of batching)."""
    return (int(seed) * 2_654_435_761 + zlib.crc32(np.asarray(ids, dtype=np.int64).tobytes())) % (2**62)


def sample_token(scores, temperature: float, top_p: float, key: int, step: int) -> int:
    """Top-p sampling at `temperature` with a generator seeded by (row key, step)."""
    import torch

    gen = torch.Generator().manual_seed((key * 1_000_003 + step) % (2**62))
    p = torch.softmax(scores.double() / temperature, dim=-1)
    sp, si = torch.sort(p, descending=True)
    cum = torch.cumsum(sp, 0)
    keep = min(int((cum < top_p).sum()) + 1, len(sp))  # the smallest set whose mass reaches top_p
    cum = cum[:keep]
    u = torch.rand((), generator=gen, dtype=torch.float64) * cum[-1]
    return int(si[min(int(torch.searchsorted(cum, u, right=True)), keep - 1)])
