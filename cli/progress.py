"""Progress for the CLI commands: samllm.progress (tqdm; timed log lines when stderr is not a terminal)."""

from __future__ import annotations

from samllm.progress import counting_bar, iterate, progress_bar, rate_text

__all__ = ["counting_bar", "iterate", "progress_bar", "rate_text"]
