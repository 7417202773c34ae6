"""finetune/checkpoint.py: checkpoints are whole or absent (atomic_dir), pruned, resumed from the newest."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from samllm.errors import SamllmError  # noqa: E402
from samllm.finetune import checkpoint as ck  # noqa: E402
from samllm.finetune.config import FinetuneConfig  # noqa: E402


@pytest.fixture
def fake_adapter(monkeypatch):
    """save_adapter without peft: a weights file holding the model's one number."""

    def save(model, folder, dtype_name):
        (folder / "adapter_model.safetensors").write_text(f"{float(model):g} {dtype_name}")

    monkeypatch.setattr(ck, "save_adapter", save)


def _opt():
    w = torch.nn.Parameter(torch.tensor([1.0, 2.0]))
    return torch.optim.AdamW([w], lr=0.1)


def test_checkpoint_holds_weights_optimizer_state_and_rng_and_keeps_the_newest(tmp_path, fake_adapter):
    opt = _opt()
    for step in (5, 10, 15):
        ck.save_checkpoint(
            tmp_path, step, 0.5 * step, opt, {"step": step, "wall_s": 1.5, "cpu_s": 2.5}, keep=2
        )
    names = [p.name for p in ck.checkpoints(tmp_path)]
    assert names == ["step-000010", "step-000015"]
    newest = tmp_path / "checkpoints" / "step-000015"
    assert (newest / "adapter_model.safetensors").read_text() == "7.5 float32"  # full precision for resume
    state = json.loads((newest / ck.STATE_NAME).read_text())
    assert state["step"] == 15 and state["wall_s"] == 1.5
    assert len(state["torch_rng"]) == len(torch.get_rng_state())
    assert torch.load(newest / ck.OPTIMIZER_NAME, weights_only=True)["param_groups"][0]["lr"] == 0.1
    assert not [p for p in (tmp_path / "checkpoints").iterdir() if p.name.startswith(".")]  # no leftovers


def test_an_interrupted_save_leaves_the_previous_checkpoint_and_no_partial_one(
    tmp_path, fake_adapter, monkeypatch
):
    opt = _opt()
    ck.save_checkpoint(tmp_path, 5, 1.0, opt, {"step": 5}, keep=2)

    def fail(*args, **kwargs):
        raise KeyboardInterrupt  # Ctrl-C while the optimizer state is written

    monkeypatch.setattr(torch, "save", fail)
    with pytest.raises(KeyboardInterrupt):
        ck.save_checkpoint(tmp_path, 10, 2.0, opt, {"step": 10}, keep=2)
    with pytest.raises(KeyboardInterrupt):  # the same step again: the old folder must survive
        ck.save_checkpoint(tmp_path, 5, 3.0, opt, {"step": 5}, keep=2)
    assert [p.name for p in (tmp_path / "checkpoints").iterdir()] == ["step-000005"]
    assert (tmp_path / "checkpoints" / "step-000005" / "adapter_model.safetensors").read_text() == "1 float32"


def test_resume_point(tmp_path, fake_adapter):
    cfg = FinetuneConfig(rank=4, threads=3)
    with pytest.raises(SamllmError, match="--resume given but no checkpoints/step-\\* folder"):
        ck.resume_point(tmp_path, cfg, resume=True)
    assert ck.resume_point(tmp_path / "new", cfg, resume=False) == (cfg, None, {})
    (tmp_path / "stray.txt").write_text("x")
    with pytest.raises(SamllmError, match="output folder exists and is not empty"):
        ck.resume_point(tmp_path, cfg, resume=False)
    saved = FinetuneConfig(rank=8, threads=1)
    ck.save_checkpoint(tmp_path, 7, 1.0, _opt(), {"step": 7, "config": saved.to_dict()}, keep=2)
    got, ckpt, state = ck.resume_point(tmp_path, cfg, resume=True)
    assert ckpt == tmp_path / "checkpoints" / "step-000007"
    assert state["step"] == 7
    assert (got.rank, got.threads) == (8, 3)  # the checkpoint's config, this machine's threads
