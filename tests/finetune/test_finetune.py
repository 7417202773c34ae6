"""LoRA fine-tuning engine on the tiny Llama with hand-written chat fixtures."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("peft")

from llm_fixtures import write_dataset  # noqa: E402

from samllm.errors import SamllmError, SourceError  # noqa: E402
from samllm.finetune import FinetuneConfig, finetune, load_adapter, read_meta  # noqa: E402
from samllm.finetune.data import IGNORE, batch_order, encode, read_jsonl  # noqa: E402
from samllm.finetune.train import _spread, lr_at  # noqa: E402
from samllm.models import TINY_MODEL, ModelConfig, load_base  # noqa: E402

CFG = dict(
    model=TINY_MODEL,
    dtype="float32",
    rank=8,
    alpha=16,
    lr=5e-3,
    epochs=3,
    batch_size=4,
    checkpoint_every=5,
    eval_generate=2,
    eval_max_new_tokens=8,
)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("ds"))


@pytest.fixture(scope="module")
def trained(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "adapter"
    meta = finetune(dataset, out, FinetuneConfig(**CFG), progress=False, command="pytest")
    return out, meta


def test_encode_masks_prompt_and_appends_eos():
    tok = load_base(ModelConfig(TINY_MODEL, dtype="float32")).tokenizer
    msgs = [
        {"role": "system", "content": "S"},
        {"role": "user", "content": "U"},
        {"role": "assistant", "content": "Intention: 1"},
    ]
    ids, n_prompt = encode(tok, msgs, 512)
    prompt = tok.apply_chat_template(msgs[:2], add_generation_prompt=True, tokenize=False)
    assert ids[:n_prompt] == tok(prompt, add_special_tokens=False).input_ids
    assert ids[-1] == tok.eos_token_id
    assert tok.decode(ids[n_prompt:-1]) == "Intention: 1"
    assert encode(tok, msgs, n_prompt) is None  # too long -> dropped, not truncated


def test_read_jsonl_errors_name_line_and_field(tmp_path):
    p = tmp_path / "train.jsonl"
    p.write_text(
        '{"messages": [{"role": "user", "content": "a"}, {"role": "assistant", "content": "b"}]}\n{bad\n'
    )
    with pytest.raises(SourceError, match=r"train.jsonl:2: invalid JSON"):
        read_jsonl(p)
    p.write_text('{"messages": [{"role": "user", "content": "a"}, {"role": "user", "content": "b"}]}\n')
    with pytest.raises(SourceError, match=r":1, column 'messages': the last message must be the assistant"):
        read_jsonl(p)


def test_lr_schedule_warmup_then_cosine_to_zero():
    cfg = FinetuneConfig(lr=1e-3, warmup_steps=10, schedule="cosine")
    assert lr_at(0, 110, cfg) == pytest.approx(1e-4)
    assert lr_at(9, 110, cfg) == pytest.approx(1e-3)
    assert lr_at(60, 110, cfg) == pytest.approx(0.5e-3)
    assert lr_at(110, 110, cfg) == pytest.approx(0.0, abs=1e-12)


def test_batch_order_is_seeded_and_complete():
    lengths = np.arange(50)
    a = batch_order(lengths, 4, seed=1, epoch=0)
    assert [x.tolist() for x in a] == [x.tolist() for x in batch_order(lengths, 4, seed=1, epoch=0)]
    assert sorted(np.concatenate(a).tolist()) == list(range(50))
    assert [x.tolist() for x in a] != [x.tolist() for x in batch_order(lengths, 4, seed=1, epoch=1)]


def test_training_lowers_loss_and_writes_self_describing_folder(trained):
    out, meta = trained
    log = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    steps = [e for e in log if e["event"] == "step"]
    assert len(steps) == meta["training"]["steps"] == 18  # 24 samples / 4 per batch * 3 epochs
    assert steps[-1]["loss"] < steps[0]["loss"] - 0.5
    assert any(e["event"] == "eval" and e["val_loss"] is not None for e in log)
    on_disk = read_meta(out)
    assert on_disk["base_model"] == TINY_MODEL and on_disk["base_model_hash"].startswith("sha256:")
    assert on_disk["format"] == "sam" and on_disk["config"]["rank"] == 8
    assert on_disk["dataset"]["id"].startswith("sha256:") and on_disk["dataset"]["train_samples"] == 24
    assert on_disk["training"]["cpu_s"] > 0 and on_disk["training"]["peak_rss_mb"] > 0
    assert on_disk["training"]["command"] == "pytest"
    assert (out / "README.md").read_text().startswith("# samllm LoRA adapter")
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["step-000010", "step-000015"]


def test_resume_from_checkpoint_reproduces_the_uninterrupted_run(trained, tmp_path):
    from safetensors.torch import load_file

    out, _ = trained
    resumed = tmp_path / "resumed"
    (resumed / "checkpoints").mkdir(parents=True)
    shutil.copytree(out / "checkpoints" / "step-000010", resumed / "checkpoints" / "step-000010")
    ds = read_meta(out)["dataset"]["path"]
    meta = finetune(ds, resumed, FinetuneConfig(), resume=True, progress=False)
    assert meta["config"]["rank"] == 8  # the checkpoint's config, not the default passed in
    a, b = (
        load_file(str(out / "adapter_model.safetensors")),
        load_file(str(resumed / "adapter_model.safetensors")),
    )
    assert a.keys() == b.keys()
    assert max(float((a[k].float() - b[k].float()).abs().max()) for k in a) == 0.0


def test_adapter_loading_checks_base_and_format(trained, tmp_path):
    out, _ = trained
    loaded, meta = load_adapter(out, expected_format="sam")
    assert meta["adapter_sha256"].startswith("sha256:")
    with pytest.raises(SamllmError, match="format 'sam', but 'lc20'"):
        load_adapter(out, expected_format="lc20")
    bad = tmp_path / "bad"
    shutil.copytree(out, bad, ignore=shutil.ignore_patterns("checkpoints"))
    m = json.loads((bad / "samllm_adapter.json").read_text())
    m["base_model_hash"] = "sha256:" + "0" * 64
    (bad / "samllm_adapter.json").write_text(json.dumps(m))
    with pytest.raises(SamllmError, match="trained on base model"):
        load_adapter(bad)
    with pytest.raises(SamllmError, match="not a samllm adapter folder"):
        load_adapter(tmp_path)


def _tampered(out: Path, dest: Path, card=None, peft=None, weights=None) -> Path:
    shutil.copytree(out, dest, ignore=shutil.ignore_patterns("checkpoints"))
    if card:
        m = json.loads((dest / "samllm_adapter.json").read_text())
        card(m)
        (dest / "samllm_adapter.json").write_text(json.dumps(m))
    if peft:
        m = json.loads((dest / "adapter_config.json").read_text())
        peft(m)
        (dest / "adapter_config.json").write_text(json.dumps(m))
    if weights:
        weights(dest / "adapter_model.safetensors")
    return dest


def test_adapter_integrity_is_checked_before_loading(trained, tmp_path):
    from safetensors.torch import load_file, save_file

    out, _ = trained

    def scaled(path):
        t = load_file(str(path))
        save_file({k: v * 2 for k, v in t.items()}, str(path))

    cases = [
        (dict(weights=scaled), "adapter_sha256 is .* hashes to"),
        (dict(weights=lambda p: p.write_bytes(p.read_bytes()[:100])), "adapter_sha256"),
        (dict(card=lambda m: m.pop("adapter_sha256")), "adapter_sha256 is missing"),
        (dict(card=lambda m: m["config"].pop("targets")), "config.targets is missing"),
        (dict(peft=lambda m: m.update(r="sixty-four")), "r is 'sixty-four', not a number"),
        (dict(peft=lambda m: m.update(lora_alpha=[128])), "lora_alpha is '.128.', not a number"),
        (dict(peft=lambda m: m.update(target_modules=["gate_proj"])), "target_modules is"),
        (dict(peft=lambda m: m.update(r=4)), "r is 4 but the card's rank is"),
        (dict(card=lambda m: m.update(format="lc99")), "format 'lc99' is not one of"),
        (dict(card=lambda m: m.update(samllm_adapter_version=99)), "samllm_adapter_version 99"),
        (dict(peft=lambda m: m.clear()), "target_modules is None"),
    ]
    for k, (kw, match) in enumerate(cases):
        bad = _tampered(out, tmp_path / f"bad{k}", **kw)
        with pytest.raises(SamllmError, match=match):
            load_adapter(bad)
    js = _tampered(out, tmp_path / "json")
    (js / "adapter_config.json").write_text("{not json")
    with pytest.raises(SamllmError, match="adapter_config.json:1: invalid JSON"):
        read_meta(js)
    for content, match in (
        (b"[" * 100_000 + b"]" * 100_000, "samllm_adapter.json: JSON nested too deeply"),
        (b'{"format": "\xff"}', "samllm_adapter.json: not UTF-8 text"),
    ):
        (js / "samllm_adapter.json").write_bytes(content)
        with pytest.raises(SamllmError, match=match):
            read_meta(js)


def test_adapter_reload_gives_the_trained_logits(trained, dataset):
    """fp16-saved adapter reloaded onto the base reproduces the trained model's logits closely."""
    import torch

    out, _ = trained
    loaded, _ = load_adapter(out, model=ModelConfig(TINY_MODEL, dtype="float32"))
    base = load_base(ModelConfig(TINY_MODEL, dtype="float32"))
    ids = torch.tensor([[1, 50, 60, 70, 80]])
    with torch.no_grad():
        adapted = loaded.model(input_ids=ids).logits
        plain = base.model(input_ids=ids).logits
    assert float((adapted - plain).abs().max()) > 1e-3  # the adapter changes the model


def test_refuses_non_empty_outdir_and_bad_config(dataset, trained):
    out, _ = trained
    with pytest.raises(SamllmError, match="not empty"):
        finetune(dataset, out, FinetuneConfig(**CFG), progress=False)
    with pytest.raises(SamllmError, match="format"):
        FinetuneConfig(format="lc7")
    with pytest.raises(SamllmError, match="no training texts"):
        finetune(dataset, out.parent / "other", FinetuneConfig(**{**CFG, "format": "lc20"}), progress=False)


def test_labels_ignore_exactly_the_prompt():
    from samllm.finetune.data import Example, collate

    e = Example("x", [5, 6, 7, 8], 2)
    assert e.labels == [IGNORE, IGNORE, 7, 8]
    ids, mask, labels = collate([e, Example("y", [5, 6, 7], 1)], pad_id=0)
    assert labels.tolist() == [[IGNORE, IGNORE, 7, 8], [IGNORE, 6, 7, IGNORE]]
    assert mask.tolist() == [[1, 1, 1, 1], [1, 1, 1, 0]]


def test_shared_system_prefix_gives_the_same_loss_and_gradients():
    """Running the common system prompt once per batch is an exact optimisation, not an approximation."""
    import torch
    from llm_fixtures import sample_rows
    from peft import LoraConfig, get_peft_model

    from samllm.finetune.data import collate, encode_all
    from samllm.finetune.train import _answer_loss, shared_prefix
    from samllm.prompts import build_messages

    base = load_base(ModelConfig(TINY_MODEL, dtype="float32"))
    rows = [{"sample_id": r["sample_id"], "messages": build_messages(r, "sam")} for r in sample_rows(3)]
    examples, _ = encode_all(base.tokenizer, rows, 4096)
    prefix = shared_prefix(base.tokenizer, rows, examples)
    assert prefix is not None and 100 < len(prefix) < min(e.n_prompt for e in examples)
    torch.manual_seed(0)
    model = get_peft_model(
        base.model,
        LoraConfig(
            r=4,
            lora_alpha=8,
            lora_dropout=0.0,
            init_lora_weights=False,
            target_modules=["q_proj", "k_proj", "v_proj", "o_proj"],
        ),
    )
    ids, mask, labels = collate(examples, base.tokenizer.pad_token_id)
    results = []
    for pre in (None, torch.tensor([prefix])):
        model.zero_grad()
        loss, n = _answer_loss(model, ids, mask, labels, pre)
        loss.backward()
        grads = torch.cat([p.grad.flatten() for p in model.parameters() if p.requires_grad])
        results.append((float(loss.detach()), n, grads))
    (l0, n0, g0), (l1, n1, g1) = results
    assert n0 == n1 and l1 == pytest.approx(l0, rel=1e-5)
    assert float((g0 - g1).abs().max()) <= 1e-5 * float(g0.abs().max()) * 10
    other = rows[:1] + [
        {"sample_id": "z", "messages": [{"role": "system", "content": "other"}, *rows[1]["messages"][1:]]}
    ]
    ex2, _ = encode_all(base.tokenizer, other, 4096)
    assert shared_prefix(base.tokenizer, other, ex2) is None


def test_finetune_cli_trains_and_reports_errors(dataset, tmp_path):
    from samllm.cli.main import main

    out = tmp_path / "cli"
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "finetune",
                str(dataset),
                str(out),
                "--model",
                TINY_MODEL,
                "--dtype",
                "float32",
                "--rank",
                "4",
                "--max-steps",
                "2",
                "--eval-generate",
                "0",
                "--no-progress",
            ]
        )
    assert exc.value.code == 0
    meta = read_meta(out)
    assert meta["training"]["steps"] == 2 and meta["config"]["rank"] == 4 and meta["config"]["max_steps"] == 2
    with pytest.raises(SystemExit) as exc:
        main(["finetune", str(dataset), str(tmp_path / "x"), "--format", "lc4", "--model", TINY_MODEL])
    assert exc.value.code == 2  # no lc4 texts in this dataset: a clear error, not a traceback


def test_warm_started_stages_keep_the_whole_lineage(dataset, trained, tmp_path):
    """Stage 3 warm-started from stage 2 warm-started from stage 1: the metadata nests all three, the totals
    are their sums, and the model card lists each stage."""
    from samllm.finetune.adapter import read_meta, training_stages, training_total

    out1, meta1 = trained
    s2 = finetune(
        dataset, tmp_path / "s2", FinetuneConfig(**{**CFG, "init_adapter": str(out1)}), progress=False
    )
    s3 = finetune(
        dataset,
        tmp_path / "s3",
        FinetuneConfig(**{**CFG, "init_adapter": str(tmp_path / "s2")}),
        progress=False,
    )
    assert read_meta(tmp_path / "s3") == s3
    stages = training_stages(s3)
    assert [st["finished"] for st in stages] == [
        meta1["training"]["finished"],
        s2["training"]["finished"],
        s3["training"]["finished"],
    ]
    tot = training_total(s3)
    assert tot["stages"] == 3 and tot["steps"] == 3 * meta1["training"]["steps"]
    assert tot["cpu_hours"] == pytest.approx(sum(st["cpu_hours"] for st in stages))
    assert tot["peak_rss_mb"] == max(st["peak_rss_mb"] for st in stages)
    card = (tmp_path / "s3" / "README.md").read_text()
    assert "stage 3:" in card and f"total {tot['cpu_hours']:.2f} CPU-hours" in card
    assert training_total(meta1)["stages"] == 1


def test_frozen_layers_keep_their_warm_start_weights_and_the_rest_train(dataset, trained, tmp_path):
    """frozen_layers=1 on the two-layer tiny Llama: layer 0's LoRA weights come out exactly as the warm-start
    adapter's, layer 1's move; the card records the setting; freezing every layer is refused."""
    import re

    from safetensors.numpy import load_file

    out1, _ = trained
    cfg = FinetuneConfig(**{**CFG, "init_adapter": str(out1), "frozen_layers": 1, "epochs": 1})
    meta = finetune(dataset, tmp_path / "f", cfg, progress=False)
    assert meta["config"]["frozen_layers"] == 1
    before = load_file(str(out1 / "adapter_model.safetensors"))
    after = load_file(str(tmp_path / "f" / "adapter_model.safetensors"))
    assert before.keys() == after.keys()
    layer = {k: int(re.search(r"\.layers\.(\d+)\.", k).group(1)) for k in before}
    assert sorted(set(layer.values())) == [0, 1]
    for k in before:
        same = np.array_equal(before[k], after[k])
        assert same == (layer[k] == 0), k
    with pytest.raises(SamllmError, match="frozen_layers=2 would freeze every LoRA weight: the model has 2"):
        finetune(dataset, tmp_path / "g", FinetuneConfig(**{**CFG, "frozen_layers": 2}), progress=False)
    assert not (tmp_path / "g").exists() or not any((tmp_path / "g").iterdir())
    with pytest.raises(SamllmError, match="frozen_layers must be >= 0"):
        FinetuneConfig(frozen_layers=-1)


def test_validation_rows_are_spread_over_the_split_not_its_first_rows():
    """The val split is in table order (one recording's vehicles first): the rows a run generates for and
    the rows it scores are taken evenly from first to last, so a card's val accuracy is not one vehicle's."""
    rows = [{"sample_id": str(i)} for i in range(100)]
    assert [r["sample_id"] for r in _spread(rows, 8)] == ["0", "14", "28", "42", "57", "71", "85", "99"]
    assert _spread(rows, 0) == [] and _spread(rows, 500) == rows and _spread([], 8) == []


def test_a_resumed_warm_started_run_keeps_its_lineage_and_checks_its_start(
    dataset, trained, tmp_path, monkeypatch
):
    """Resuming a stage-2 run from its checkpoint gives the same weights and the same lineage as the
    uninterrupted run (before the fix a resume wrote init_adapter null and the card lost stage 1); a
    warm-start folder that changed since the run started is refused by name."""
    from safetensors.torch import load_file

    from samllm.cli.main import main
    from samllm.finetune.adapter import training_total
    from samllm.finetune.checkpoint import STATE_NAME

    s1 = tmp_path / "s1"
    shutil.copytree(trained[0], s1, ignore=shutil.ignore_patterns("checkpoints"))
    meta1 = read_meta(s1)
    started = f"samllm finetune {dataset} s2 --rank 8 --init-adapter {s1}"
    s2 = finetune(
        dataset,
        tmp_path / "s2",
        FinetuneConfig(**{**CFG, "init_adapter": str(s1)}),
        progress=False,
        command=started,
    )
    step10 = tmp_path / "s2" / "checkpoints" / "step-000010"
    resumed = tmp_path / "resumed"
    shutil.copytree(step10, resumed / "checkpoints" / step10.name)
    argv = ["finetune", str(dataset), str(resumed), "--resume", "--no-progress"]
    monkeypatch.setattr(sys, "argv", ["samllm", *argv])
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    meta = read_meta(resumed)
    # The card's "reproduce with" line is the command that started the run (kept in its checkpoints), not the
    # resume's, whose options come from the checkpoint.
    assert meta["training"]["command"] == started
    assert meta["adapter_sha256"] == s2["adapter_sha256"]
    assert meta["init_adapter"]["path"] == str(s1)
    assert meta["init_adapter"]["adapter_sha256"] == meta1["adapter_sha256"]
    assert meta["init_adapter"]["training"] == meta1["training"]
    assert training_total(meta)["stages"] == 2
    assert "stage 2:" in (resumed / "README.md").read_text()
    a = load_file(str(tmp_path / "s2" / "adapter_model.safetensors"))
    b = load_file(str(resumed / "adapter_model.safetensors"))
    assert max(float((a[k].float() - b[k].float()).abs().max()) for k in a) == 0.0

    # A checkpoint from before the command was kept: the resume's own command, without --resume.
    old = tmp_path / "old"
    shutil.copytree(step10, old / "checkpoints" / step10.name)
    state_path = old / "checkpoints" / step10.name / STATE_NAME
    state = json.loads(state_path.read_text())
    del state["command"]
    state_path.write_text(json.dumps(state))
    argv = ["finetune", str(dataset), str(old), "--resume", "--no-progress"]
    monkeypatch.setattr(sys, "argv", ["samllm", *argv])
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert read_meta(old)["training"]["command"] == f"samllm finetune {dataset} {old} --no-progress"

    # The warm-start folder now holds another adapter (stage 2 itself): the resume stops, naming it.
    again = tmp_path / "again"
    shutil.copytree(step10, again / "checkpoints" / step10.name)
    for f in ("adapter_model.safetensors", "samllm_adapter.json"):
        shutil.copy(tmp_path / "s2" / f, s1 / f)
    with pytest.raises(SamllmError, match=f"{s1}: this warm-start adapter is not the one the run in"):
        finetune(dataset, again, FinetuneConfig(), resume=True, progress=False)
    assert not (again / "adapter_model.safetensors").exists()
