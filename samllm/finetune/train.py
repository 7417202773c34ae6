"""`finetune`: LoRA-fine-tune a base model on a dataset's texts and write a self-describing adapter folder.

The run is put together here (data, base model, LoRA, optimizer, resume point) and recorded here (the
adapter card, the model card); the pieces with one job each live beside it: `loop` (schedule, micro-batch
plan, optimizer steps, periodic log/eval/checkpoint), `loss` (answer-only NLL), `checkpoint` (exact
resume, written through `store.atomic.atomic_dir`) and `evaluate` (parse rate of greedy answers).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import re
import time
from pathlib import Path
from typing import Any

from samllm.errors import SamllmError
from samllm.finetune import data as fdata
from samllm.finetune.adapter import (
    META_NAME,
    META_VERSION,
    WEIGHTS_NAME,
    adapter_sha256,
    card_grid,
    card_sam_model,
    format_version,
    training_stages,
    training_total,
)
from samllm.finetune.checkpoint import STATE_NAME, install_adapter, restore, resume_point, rss_mb
from samllm.finetune.config import FinetuneConfig, default_max_new_tokens
from samllm.finetune.evaluate import evaluate_parse
from samllm.finetune.loop import LOG_NAME, Clock, Run, TrainLog, lr_at, plan_batches, train_loop
from samllm.finetune.loss import answer_loss, evaluate_loss, shared_prefix
from samllm.models import ModelConfig, load_base

# Kept importable from here (tests and older callers import them from samllm.finetune.train).
_answer_loss = answer_loss
__all__ = [
    "LOG_NAME",
    "STATE_NAME",
    "DatasetFiles",
    "evaluate_loss",
    "evaluate_parse",
    "find_dataset",
    "finetune",
    "lr_at",
    "model_card",
    "shared_prefix",
]


@dataclasses.dataclass
class DatasetFiles:
    """The JSONL files of one answer format and a stable id of their content."""

    train: list[Path]
    val: Path | None
    dataset_id: str
    root: Path


def find_dataset(path: str | Path, fmt: str, train_splits: tuple[str, ...] = ("train",)) -> DatasetFiles:
    """Locate the JSONL texts of `fmt` in a `samllm dataset` output folder (DATASET/jsonl/<fmt>/) or a
    folder that holds <split>.jsonl directly; `train_splits` are trained on, val.jsonl is validated on.

    Raises:
        SamllmError: a training split is missing.
    """
    root = Path(path)
    for cand in (root / "jsonl" / fmt, root):
        if all((cand / f"{s}.jsonl").is_file() for s in train_splits):
            train = [cand / f"{s}.jsonl" for s in train_splits]
            val_path = cand / "val.jsonl"
            val = val_path if val_path.is_file() and "val" not in train_splits else None
            return DatasetFiles(train, val, fdata.files_sha256(train + ([val] if val else [])), root)
    want = ", ".join(f"{s}.jsonl" for s in train_splits)
    raise SamllmError(
        f"{root}: no training texts for format {fmt!r} (expected {want} in {root}/jsonl/{fmt}/)"
    )


def finetune(
    dataset: str | Path,
    outdir: str | Path,
    cfg: FinetuneConfig | None = None,
    *,
    resume: bool = False,
    progress: bool = True,
    command: str | None = None,
) -> dict:
    """LoRA-fine-tune a base model on a dataset's texts for one answer format; write a self-describing
    adapter folder.

    Args:
        dataset: a `samllm dataset` output folder (or a folder with train.jsonl / val.jsonl).
        outdir: output folder: adapter_model.safetensors, adapter_config.json, samllm_adapter.json (base
            model id + hash, format + version, dataset id, full config, measured training time, CPU time,
            peak RSS), README.md (model card), train_log.jsonl, checkpoints/step-N/.
        cfg: the configuration (ignored on resume: the checkpoint's configuration is used, except threads).
        resume: continue from the newest checkpoint in outdir with the same data order, optimizer and RNG.
        progress: show a progress bar with the loss on stderr.
        command: the command line to record in the metadata.

    Returns:
        the metadata dict written to samllm_adapter.json.
    """
    import torch

    outdir = Path(outdir)
    cfg, ckpt, state = resume_point(outdir, cfg or FinetuneConfig(), resume)
    outdir.mkdir(parents=True, exist_ok=True)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    files = find_dataset(dataset, cfg.format, cfg.train_splits)
    # A resumed run is reproduced by the command that started it (kept in its checkpoints), not the resume's.
    command = state.get("command") or command
    r, setup = _setup(cfg, outdir, files, ckpt, state)
    r.command = command
    try:
        if ckpt is None:
            r.log.write(
                {
                    "event": "start",
                    "config": cfg.to_dict(),
                    "train_samples": len(r.train),
                    "dropped_too_long": setup.dropped,
                    "val_samples": len(r.val),
                    "total_steps": r.plan.total,
                    "shared_prefix_tokens": len(setup.prefix) if setup.prefix else 0,
                    "base_model_hash": setup.base.model_hash,
                    **_versions(),
                }
            )
        else:
            r.log.write({"event": "resume", "step": setup.start_step, "checkpoint": str(ckpt)})
        last_loss = train_loop(r, setup.start_step, progress)
        return _finish(r, setup, files, last_loss, command)
    finally:
        r.log.close()


@dataclasses.dataclass
class _Setup:
    """What the run was made from, beside the loop's `Run`: for the start log and the adapter card."""

    base: Any
    prompt_style: str
    dropped: int
    val_dropped: int
    init_meta: dict | None
    prefix: list[int] | None
    start_step: int


def _spread(rows: list[dict], n: int) -> list[dict]:
    """At most `n` of `rows`, evenly spaced over them: the validation split is in table order (recording by
    recording, vehicle by vehicle), so its first rows are a few vehicles' keep-lane samples of one
    recording."""
    from samllm.samples.subset import evenly_spaced

    return [rows[int(i)] for i in evenly_spaced(len(rows), n)] if n > 0 else []


def _setup(
    cfg: FinetuneConfig, outdir: Path, files: DatasetFiles, ckpt: Path | None, state: dict
) -> tuple[Run, _Setup]:
    """Data, base model, LoRA model, optimizer, batch plan and (on resume) the checkpoint's state, in the
    order that makes a resumed run draw the same random numbers as an uninterrupted one."""
    import torch

    train_rows, val_rows, prompt_style = _read_rows(files, cfg)
    torch.manual_seed(cfg.seed)
    base = load_base(ModelConfig(model=cfg.model, dtype=cfg.dtype, device=cfg.device))
    tok = base.tokenizer
    train, dropped = fdata.encode_all(tok, train_rows, cfg.max_length)
    val, val_dropped = fdata.encode_all(tok, _spread(val_rows, cfg.eval_samples), cfg.max_length)
    if not train:
        raise SamllmError(f"{files.train[0]}: every sample is longer than max_length={cfg.max_length} tokens")
    model, init_meta = _lora_model(base, cfg, warm_start=ckpt is None)
    init_sha = None if init_meta is None else init_meta.get("adapter_sha256")
    started_from = state.get("init_adapter_sha256")
    if ckpt is not None and started_from and init_sha != started_from:
        raise SamllmError(
            f"{cfg.init_adapter}: this warm-start adapter is not the one the run in {outdir} started from "
            f"(adapter_sha256 {init_sha}, the checkpoint's {started_from}); the card's lineage would be wrong"
        )
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    prefix = (
        shared_prefix(tok, train_rows, train)
        if cfg.shared_prefix and not cfg.gradient_checkpointing
        else None
    )
    plan = plan_batches(train, cfg)
    start_step, wall_before, cpu_before = (0, 0.0, 0.0) if ckpt is None else restore(ckpt, model, opt, state)
    run = Run(
        cfg=cfg,
        outdir=outdir,
        model=model,
        opt=opt,
        params=params,
        tokenizer=tok,
        pad_id=tok.pad_token_id,
        device=base.device,
        train=train,
        val=val,
        val_rows=_spread(val_rows, cfg.eval_generate),
        plan=plan,
        log=TrainLog(outdir),
        clock=Clock(wall_before, cpu_before),
        prefix_t=None if prefix is None else torch.tensor([prefix], device=base.device),
        val_prefix=prefix if prefix is not None and shared_prefix(tok, train_rows, val) == prefix else None,
        peak_before=state.get("peak_rss_mb", 0.0),
        init_sha256=init_sha,
        max_new_tokens=cfg.eval_max_new_tokens or default_max_new_tokens(cfg.format),
    )
    return run, _Setup(base, prompt_style, dropped, val_dropped, init_meta, prefix, start_step)


def _finish(r: Run, setup: _Setup, files: DatasetFiles, last_loss: float | None, command: str | None) -> dict:
    """Write the final adapter, samllm_adapter.json (checked as an AdapterCard first) and README.md; log
    the end. Returns the metadata."""
    from samllm.finetune.card import AdapterCard

    wall, cpu = r.clock.elapsed()
    peak = max(r.peak_before, rss_mb())
    install_adapter(r.model, r.outdir, r.cfg.save_dtype)
    meta = _adapter_meta(r, setup, files)
    meta["training"] = _training_meta(r, last_loss, (wall, cpu, peak), setup.base, command)
    meta = {k: meta[k] for k in _META_ORDER}
    AdapterCard.from_dict(meta, str(r.outdir / META_NAME)).save(r.outdir)
    (r.outdir / "README.md").write_text(model_card(meta))
    r.log.write({"event": "done", "wall_s": wall, "cpu_s": cpu, "peak_rss_mb": peak})
    return meta


def _read_rows(files: DatasetFiles, cfg: FinetuneConfig) -> tuple[list[dict], list[dict], str]:
    """(training rows after max_train_samples and lane-change oversampling, validation rows, prompt style)."""
    train_rows = [row for f in files.train for row in fdata.read_jsonl(f)]
    val_rows = fdata.read_jsonl(files.val) if files.val else []
    prompt_style = _prompt_style(train_rows + val_rows, cfg.prompt_style, files.root)
    if cfg.max_train_samples is not None:
        train_rows = train_rows[: cfg.max_train_samples]
    if cfg.lc_oversample > 1:
        train_rows = [
            r for r in train_rows for _ in range(cfg.lc_oversample if r.get("intention") in (1, 2) else 1)
        ]
    return train_rows, val_rows, prompt_style


def _lora_model(base, cfg: FinetuneConfig, warm_start: bool) -> tuple:
    """(the peft model over `base.model`, the warm-start adapter's metadata or None).

    With `init_adapter` the LoRA weights start from that adapter's (with `warm_start`: not on a resume,
    whose checkpoint holds the weights); it must share the base model (another answer format is allowed:
    it shares the prompt-reading skills). Its metadata is read on a resume too: the card's lineage needs it.
    """
    import torch
    from peft import LoraConfig, get_peft_model, set_peft_model_state_dict
    from safetensors.torch import load_file

    # peft declares lora_alpha an int, but uses it only in the float scaling alpha / r (the paper's 128.0).
    lora = LoraConfig(
        r=cfg.rank,
        lora_alpha=cfg.alpha,  # type: ignore[arg-type]
        lora_dropout=cfg.dropout,
        target_modules=list(cfg.targets),
        task_type="CAUSAL_LM",
        bias="none",
    )
    torch.manual_seed(cfg.seed)
    try:
        model = get_peft_model(base.model, lora)
    except ValueError as exc:  # peft: "Target modules ... not found in the base model"
        raise SamllmError(f"LoRA targets {list(cfg.targets)}: {exc}") from exc
    init_meta = None
    if cfg.init_adapter:
        from samllm.finetune.adapter import check_compatible, read_meta

        init_meta = read_meta(Path(cfg.init_adapter))
        check_compatible(init_meta, Path(cfg.init_adapter), base, None)
        if warm_start:
            state_init = load_file(str(Path(cfg.init_adapter) / WEIGHTS_NAME))
            set_peft_model_state_dict(model, {k: v.float() for k, v in state_init.items()})
    _freeze_lower_layers(model, cfg.frozen_layers)
    if cfg.gradient_checkpointing:
        model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
    return model, init_meta


#: The decoder layer of a LoRA weight in peft's names (Llama, SmolLM2, Mistral: "...layers.12.self_attn...").
_LAYER = re.compile(r"\.layers\.(\d+)\.")


def _freeze_lower_layers(model, n: int) -> None:
    """Keep the LoRA weights of decoder layers 0..n-1 as they start (the warm-start adapter's, or a fresh
    adapter's zero update) so that the backward pass stops at layer n: with half the layers frozen a training
    step costs 0.72x the CPU (bench/train_step.py). The frozen weights are saved with the rest."""
    if n == 0:
        return
    layers = {int(m.group(1)) for name, _ in model.named_parameters() if (m := _LAYER.search(name))}
    if not layers:
        raise SamllmError("frozen_layers: the model's parameter names give no decoder layer numbers")
    if n >= max(layers) + 1:
        raise SamllmError(
            f"frozen_layers={n} would freeze every LoRA weight: the model has {max(layers) + 1} decoder "
            "layers"
        )
    for name, p in model.named_parameters():
        if "lora_" in name and (m := _LAYER.search(name)) and int(m.group(1)) < n:
            p.requires_grad = False


#: Key order of samllm_adapter.json.
_META_ORDER = (
    "samllm_adapter_version",
    "base_model",
    "base_model_id",
    "base_model_hash",
    "format",
    "format_version",
    "prompt_style",
    "dataset",
    "time_grid",
    "sam_model",
    "config",
    "init_adapter",
    "training",
    "adapter_dtype",
    "adapter_sha256",
    "adapter_bytes",
)


def _adapter_meta(r: Run, setup: _Setup, files: DatasetFiles) -> dict:
    """samllm_adapter.json but its "training" part: base model, format, dataset, decoding, lineage and
    weights."""
    cfg, base, init_meta, outdir = r.cfg, setup.base, setup.init_meta, r.outdir
    settings = _dataset_settings(files.root)
    return {
        "samllm_adapter_version": META_VERSION,
        "base_model": cfg.model,
        "base_model_id": base.model_id,
        "base_model_hash": base.model_hash,
        "format": cfg.format,
        "format_version": format_version(cfg.format),
        "prompt_style": setup.prompt_style,
        "dataset": {
            "id": files.dataset_id,
            "path": str(files.root),
            "train_files": [str(f) for f in files.train],
            "val_file": str(files.val) if files.val else None,
            "train_samples": len(r.train),
            "dropped_too_long": setup.dropped,
            "val_samples_scored": len(r.val),
            "val_dropped_too_long": setup.val_dropped,
            **settings,
        },
        # How the answers it learned are decoded: their times and the SAM variant of their parameters.
        "time_grid": card_grid({"dataset": settings}).to_dict(),
        "sam_model": card_sam_model({"dataset": settings}),
        "config": cfg.to_dict(),
        "init_adapter": None
        if init_meta is None
        else {
            "path": cfg.init_adapter,
            "adapter_sha256": init_meta.get("adapter_sha256"),
            "training": init_meta.get("training"),
            "config": init_meta.get("config"),
            "init_adapter": init_meta.get("init_adapter"),
        },  # the whole lineage, for the total cost
        "adapter_dtype": cfg.save_dtype,
        "adapter_sha256": adapter_sha256(outdir),
        "adapter_bytes": (outdir / WEIGHTS_NAME).stat().st_size,
    }


def _training_meta(
    r: Run, last_loss: float | None, cost: tuple[float, float, float], base, command: str | None
) -> dict:
    """The "training" part of samllm_adapter.json: steps, losses, validation, cost (s, MB), environment."""
    import torch

    wall, cpu, peak = cost
    plan, cfg, last_eval = r.plan, r.cfg, r.last_eval
    return {
        "steps": plan.total,
        "epochs": plan.total * cfg.grad_accum / plan.per_epoch,
        "final_train_loss": last_loss,
        "val_loss": last_eval.get("val_loss"),
        "val_parse_rate": last_eval.get("parse_rate"),
        "val_intention_acc": last_eval.get("intention_acc"),
        "wall_s": wall,
        "cpu_s": cpu,
        "cpu_hours": cpu / 3600.0,
        "peak_rss_mb": peak,
        "threads": torch.get_num_threads(),
        "dtype": base.dtype,
        "device": base.device,
        "command": command,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        **_versions(),
    }


def _versions() -> dict:
    import peft
    import torch
    import transformers

    return {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "transformers": transformers.__version__,
        "peft": peft.__version__,
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
    }


def model_card(meta: dict) -> str:
    """A short Markdown model card from the adapter metadata."""
    c, t, d = meta["config"], meta["training"], meta["dataset"]
    lines = [
        f"# samllm LoRA adapter ({meta['format']} answers)",
        "",
        f"- Base model: `{meta['base_model_id']}` (`{meta['base_model']}`), hash `{meta['base_model_hash']}`",
        f"- Answer format: `{meta['format']}` version {meta.get('format_version')}; prompt style "
        f"`{meta.get('prompt_style') or 'samllm'}`",
        f"- LoRA: r={c['rank']}, alpha={c['alpha']}, dropout={c['dropout']}, "
        f"targets {', '.join(c['targets'])}; "
        f"weights stored as {meta['adapter_dtype']} ({meta['adapter_bytes'] / 1e6:.1f} MB)",
        f"- Data: `{d['path']}` (id `{d['id'][:23]}...`), {d['train_samples']} training samples "
        f"({d['dropped_too_long']} dropped as longer than {c['max_length']} tokens)"
        + (
            "; lane changes sampled "
            f"{', '.join(f'{o:g}' for o in d['sample_config']['lc_offsets'])} s before the "
            f"crossing"
            if d.get("sample_config", {}).get("lc_offsets")
            else ""
        )
        + (f"; recordings: {d['simulation']}" if d.get("simulation") else ""),
        f"- Training: {t['steps']} steps ({t['epochs']:.2f} epochs), batch {c['batch_size']} x accumulation "
        f"{c['grad_accum']}, lr {c['lr']} ({c['schedule']}), seed {c['seed']}, {t['dtype']} on {t['device']}",
        f"- Cost: {t['wall_s'] / 3600:.2f} h wall, {t['cpu_hours']:.2f} CPU-hours, "
        f"peak RSS {t['peak_rss_mb']:.0f} MB, "
        f"{t['threads']} threads",
        *(
            [
                f"- Warm-started from `{meta['init_adapter']['path']}`: "
                + "; ".join(
                    f"stage {i + 1}: {st['steps']} steps, {st['cpu_hours']:.2f} CPU-hours, peak RSS "
                    f"{st['peak_rss_mb']:.0f} MB"
                    for i, st in enumerate(training_stages(meta))
                )
                + f"; total {training_total(meta)['cpu_hours']:.2f} CPU-hours"
            ]
            if meta.get("init_adapter")
            else []
        ),
        f"- Final train loss {t['final_train_loss']}; val loss {t['val_loss']}; val parse rate "
        f"{t['val_parse_rate']}; val intention accuracy {t['val_intention_acc']}",
        "",
        "Reproduce with:",
        "",
        "```",
        t.get("command") or "samllm finetune DATASET OUTDIR (see config in samllm_adapter.json)",
        "```",
        "",
        "Load with `samllm.finetune.load_adapter(folder)` or `samllm predict DATASET --predictor llm "
        "--adapter FOLDER`; loading checks the base-model hash and the answer format.",
        "",
    ]
    return "\n".join(lines)


def _dataset_settings(root: Path) -> dict:
    """What the adapter card records of how its dataset was made: the sample config (phases, windows) from
    the dataset's stats.json, and a summary of the simulator settings of its recordings when they are
    simulated (XX_simulation.json beside the source files named in the stats)."""
    try:
        stats = json.loads((Path(root) / "stats.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    out: dict = {}
    if isinstance(stats.get("config"), dict):
        out["sample_config"] = stats["config"]
    for key in ("time_grid", "sam_model"):
        if stats.get(key) is not None:
            out[key] = stats[key]
    if isinstance(stats.get("simulation"), str):
        out["simulation"] = stats["simulation"]
    return out


def _prompt_style(rows: list[dict], wanted: str | None, root: Path) -> str:
    """The one prompt style of the dataset's JSONL rows (older datasets: samllm), checked against `wanted`."""
    styles = sorted({r.get("prompt_style") or "samllm" for r in rows})
    if len(styles) > 1:
        raise SamllmError(f"{root}: the JSONL files mix prompt styles {', '.join(styles)}")
    style = styles[0] if styles else (wanted or "samllm")
    if wanted is not None and wanted != style:
        raise SamllmError(
            f"{root}: the dataset's prompts are in the {style!r} style, not {wanted!r}; rebuild it with "
            f"`samllm dataset ... --prompt-style {wanted}`"
        )
    return style
