"""Replay a recording through a predictor into an annotated MCAP (`samllm replay`)."""

from samllm.replay.queries import event_queries, stream_queries, strip_future
from samllm.replay.run import ReplayResult, replay

__all__ = ["ReplayResult", "event_queries", "replay", "strip_future", "stream_queries"]
