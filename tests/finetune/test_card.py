"""The adapter card (samllm_adapter.json) as a versioned dataclass: typed, round-tripped, checked on load."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from samllm.errors import SamllmError
from samllm.finetune.card import AdapterCard
from samllm.timegrid import TimeGrid

SHIPPED = Path(__file__).resolve().parents[2] / "adapters" / "smollm2-135m-sam_ca"


def test_the_shipped_card_loads_typed_with_its_grid_and_sam_variant():
    card = AdapterCard.load(SHIPPED)
    assert card.format == "sam_ca" and card.prompt_style == "samllm" and card.version == 1
    assert card.time_grid == TimeGrid() and card.sam_model == "consistent"  # from its dataset's sample config
    assert card.config["rank"] == 64 and card.adapter_sha256.startswith("sha256:")
    text = card.model_card()
    assert "sam_ca v1" in text and "horizon 4 s" in text and "rank 64" in text
    card.check(SHIPPED)


def test_save_load_round_trip_keeps_unknown_fields(tmp_path):
    folder = tmp_path / "a"
    shutil.copytree(SHIPPED, folder)
    raw = json.loads((folder / "samllm_adapter.json").read_text())
    raw["future_field"] = {"kept": True}
    (folder / "samllm_adapter.json").write_text(json.dumps(raw))
    card = AdapterCard.load(folder)
    assert card.extra == {"future_field": {"kept": True}}
    card.save(folder)
    again = json.loads((folder / "samllm_adapter.json").read_text())
    assert again["future_field"] == {"kept": True}
    assert again["time_grid"] == TimeGrid().to_dict() and again["sam_model"] == "consistent"
    assert AdapterCard.load(folder) == card


@pytest.mark.parametrize(
    "field,value,message",
    [
        ("format", 3, "format 3 is not one of"),
        ("config", [], "field 'config' must be a dict"),
        ("samllm_adapter_version", 7, "samllm_adapter_version 7"),
        ("time_grid", {"horizon_s": 0}, "horizon_s must be positive"),
        ("sam_model", "nope", "sam_model 'nope'"),
    ],
)
def test_a_wrong_field_is_named(tmp_path, field, value, message):
    folder = tmp_path / "a"
    shutil.copytree(SHIPPED, folder)
    raw = json.loads((folder / "samllm_adapter.json").read_text())
    raw[field] = value
    (folder / "samllm_adapter.json").write_text(json.dumps(raw))
    with pytest.raises(SamllmError, match=message):
        AdapterCard.load(folder)
