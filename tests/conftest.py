"""Shared fixtures: small recordings made by the project (hand-made and kinematic synthetic)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

# tests/ mirrors the source layout (tests/converters, tests/store, ...); the shared fixture modules stay here
# (llm_fixtures, rosbag_fixtures, ...) and are imported by name from every folder
sys.path.insert(0, str(Path(__file__).resolve().parent))

from samllm.synthetic import write_synthetic_highd


@pytest.fixture(scope="session")
def synthetic_prefix(tmp_path_factory) -> Path:
    """A 40-vehicle, 2,000-frame synthetic highD recording (id 01) with lane changes in both directions."""
    return write_synthetic_highd(
        tmp_path_factory.mktemp("synthetic"), num_vehicles=40, num_frames=2000, seed=3
    )


@pytest.fixture(scope="session")
def synthetic_recording(synthetic_prefix):
    from samllm.converters.highd import find_recordings, read_recording

    return read_recording(find_recordings(synthetic_prefix)[0])


@pytest.fixture(scope="session")
def tiny_adapter(tmp_path_factory) -> Path:
    """A LoRA adapter of the tiny random Llama, fine-tuned one epoch on 8 samples (read-only for tests)."""
    pytest.importorskip("peft")
    from llm_fixtures import write_dataset

    from samllm.finetune import FinetuneConfig, finetune

    root = tmp_path_factory.mktemp("llm")
    ds = write_dataset(root / "ds", n_train=8, n_val=2)
    finetune(
        ds,
        root / "adapter",
        FinetuneConfig(
            model="tiny-random-llama", dtype="float32", rank=4, epochs=1, batch_size=4, eval_generate=0
        ),
        progress=False,
    )
    return root / "adapter"
