"""The 8 neighbour slots around a target vehicle and the column names that hold them in a sample row."""

from __future__ import annotations

#: Slot ids in prompt order, with the names the prompt prints (LC-LLM's wording).
SLOTS: tuple[str, ...] = (
    "ahead",
    "behind",
    "left_front",
    "left",
    "left_rear",
    "right_front",
    "right",
    "right_rear",
)
SLOT_LABELS: dict[str, str] = {
    "ahead": "Ahead",
    "behind": "Behind",
    "left_front": "Left front",
    "left": "Left",
    "left_rear": "Left rear",
    "right_front": "Right front",
    "right": "Right",
    "right_rear": "Right rear",
}
#: Per-slot fields: neighbour id, class, speed along the target's x (m/s), centre offset along x and y in
#: the target frame (m, + ahead / + left) and bumper-to-bumper gap along x (m, 0 when the boxes overlap).
SLOT_FIELDS: tuple[str, ...] = ("id", "class", "vx", "dx", "dy", "gap")


def slot_column(slot: str, field: str) -> str:
    """Column name of one slot field, e.g. `nb_left_front_vx`."""
    return f"nb_{slot}_{field}"


def slot_present(row: dict, slot: str) -> bool:
    """Whether a sample row has a neighbour in `slot`: an id (samllm samples) or, for imported scenes that
    name no ids (LC-LLM), a speed."""
    return row.get(slot_column(slot, "id")) is not None or row.get(slot_column(slot, "vx")) is not None
