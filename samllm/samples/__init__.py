"""Prediction samples from unified recordings: lane-change events, keep-lane samples, scene features."""

from samllm.samples.slots import SLOT_FIELDS, SLOT_LABELS, SLOTS, slot_column

__all__ = ["SLOTS", "SLOT_FIELDS", "SLOT_LABELS", "slot_column"]
