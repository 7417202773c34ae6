"""The LoRA training loop: answer-only causal-LM loss, checkpoints with exact resume, validation, metadata.

A plain torch loop rather than the HF Trainer: it needs few features (gradient accumulation, a warm-up
+ cosine schedule, periodic checkpoints, a JSON-lines log) and keeping them explicit makes the resume
exact (same data order, optimizer and RNG state) and the CPU cost easy to measure.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import resource
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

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
    write_json_atomic,
)
from samllm.finetune.config import FinetuneConfig, default_max_new_tokens
from samllm.models import ModelConfig, load_base
from samllm.models.constraints import PointCount
from samllm.models.generate import generate

LOG_NAME = "train_log.jsonl"
STATE_NAME = "trainer_state.json"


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


def lr_at(step: int, total: int, cfg: FinetuneConfig) -> float:
    """Learning rate for optimizer step `step` (0-based): linear warm-up, then cosine/linear/constant."""
    warm = cfg.warmup_steps if cfg.warmup_steps is not None else int(round(cfg.warmup_ratio * total))
    if warm > 0 and step < warm:
        return cfg.lr * (step + 1) / warm
    if cfg.schedule == "constant" or total <= warm:
        return cfg.lr
    frac = (step - warm) / max(1, total - warm)
    if cfg.schedule == "linear":
        return cfg.lr * (1.0 - frac)
    return cfg.lr * 0.5 * (1.0 + math.cos(math.pi * frac))


def _answer_loss(model, ids, mask, labels, prefix=None):
    """(sum of token NLL over answer tokens, number of answer tokens).

    The LM head runs on answer positions only (saves its cost on the masked prompt). With `prefix` (a
    (1, P) tensor that starts every row, e.g. the shared system prompt), the prefix goes through the
    model once and its keys/values are repeated over the batch: the same loss and gradients as running
    every full row (the gradient through the repeated prefix sums over the rows), at a fraction of the
    cost when the system prompt is a large share of each sequence.
    """
    import torch
    import torch.nn.functional as F

    inner = model.get_base_model() if hasattr(model, "get_base_model") else model
    decoder = inner.get_decoder()
    if prefix is None:
        hidden = decoder(input_ids=ids, attention_mask=mask).last_hidden_state
        target = labels[:, 1:]
    else:
        n_prefix, width = prefix.shape[1], ids.shape[1]
        out = decoder(input_ids=prefix, use_cache=True)
        cache = out["cache"] if "cache" in out else out.past_key_values  # renamed in transformers 5.x
        cache.batch_repeat_interleave(ids.shape[0])
        pos = torch.arange(n_prefix, width, device=ids.device).unsqueeze(0).expand(ids.shape[0], -1)
        hidden = decoder(
            input_ids=ids[:, n_prefix:], attention_mask=mask, cache=cache, position_ids=pos, use_cache=False
        ).last_hidden_state
        target = labels[:, n_prefix + 1 :]
    keep = target != fdata.IGNORE
    h = hidden[:, :-1][keep]
    logits = inner.get_output_embeddings()(h).float()
    loss = F.cross_entropy(logits, target[keep], reduction="sum")
    return loss, int(keep.sum().item())


def shared_prefix(tokenizer, rows: list[dict], examples: list[fdata.Example]) -> list[int] | None:
    """Token ids of the system turn when every example starts with exactly those ids, else None."""
    if not rows or rows[0]["messages"][0]["role"] != "system":
        return None
    text = tokenizer.apply_chat_template(rows[0]["messages"][:1], tokenize=False)
    ids = tokenizer(text, add_special_tokens=False).input_ids
    n = len(ids)
    if n < 8 or any(e.input_ids[:n] != ids or e.n_prompt <= n for e in examples):
        return None
    return ids


def evaluate_loss(
    model, examples: list[fdata.Example], pad_id: int, batch_size: int, prefix: list[int] | None = None
) -> float | None:
    """Mean answer-token NLL (nats) over `examples`."""
    import torch

    if not examples:
        return None
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    total, count = 0.0, 0
    with torch.no_grad():
        for i in range(0, len(examples), batch_size):
            ids, mask, labels = fdata.collate(examples[i : i + batch_size], pad_id)
            pre = None if prefix is None else torch.tensor([prefix], device=device)
            loss, n = _answer_loss(model, ids.to(device), mask.to(device), labels.to(device), pre)
            total += float(loss)
            count += n
    model.train(was_training)
    return total / max(1, count)


def evaluate_parse(
    model, tokenizer, rows: list[dict], fmt: str, max_new_tokens: int, batch_size: int
) -> dict:
    """Greedy answers on `rows`: share that parse, and intention accuracy where rows carry "intention"."""
    if not rows:
        return {}
    try:
        from samllm.prompts import parse_answer
        from samllm.prompts.formats import get_format
    except ImportError:
        return {"parse_rate": None, "note": "samllm.prompts not available"}
    was_training = model.training
    model.eval()
    tokenizer.padding_side = "left"
    # decoded as the llm predictor decodes (point-count constraint), so the parse rate is the one it will see
    gens = generate(
        model,
        tokenizer,
        [r["messages"][:-1] for r in rows],
        max_new_tokens=max_new_tokens,
        batch_size=batch_size,
        constraint=PointCount(tokenizer, get_format(fmt).n_points),
    )
    model.train(was_training)
    parsed = [parse_answer(g.text, fmt) for g in gens]
    ok = [p.ok for p in parsed]
    labelled = [
        (p.intention, r.get("intention")) for p, r in zip(parsed, rows, strict=True) if "intention" in r
    ]
    out = {
        "parse_rate": float(np.mean(ok)),
        "gen_tokens_mean": float(np.mean([len(g.token_ids) for g in gens])),
    }
    if labelled:
        out["intention_acc"] = float(np.mean([a == b for a, b in labelled]))
    return out


def _save_adapter(model, folder: Path, dtype_name: str) -> None:
    """Adapter weights (cast to `dtype_name`) + adapter_config.json into `folder`."""
    import torch
    from peft import get_peft_model_state_dict
    from safetensors.torch import save_file

    state = get_peft_model_state_dict(model)
    dtype = getattr(torch, dtype_name)
    state = {k: v.detach().to("cpu", dtype).contiguous() for k, v in state.items()}
    save_file(state, str(folder / WEIGHTS_NAME), metadata={"format": "pt"})
    model.peft_config["default"].save_pretrained(str(folder))


def _checkpoints(outdir: Path) -> list[Path]:
    ck = outdir / "checkpoints"
    return sorted(ck.glob("step-*")) if ck.is_dir() else []


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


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
    from peft import LoraConfig, get_peft_model, set_peft_model_state_dict
    from safetensors.torch import load_file

    from samllm.progress import is_quiet, progress_bar

    outdir = Path(outdir)
    cfg = cfg or FinetuneConfig()
    state: dict = {}
    ckpt: Path | None = None
    if resume:
        cks = _checkpoints(outdir)
        if not cks:
            raise SamllmError(f"{outdir}: --resume given but no checkpoints/step-* folder to resume from")
        ckpt = cks[-1]
        state = json.loads((ckpt / STATE_NAME).read_text())
        threads = cfg.threads
        cfg = FinetuneConfig.from_dict(state["config"])
        cfg.threads = threads
    elif outdir.exists() and any(outdir.iterdir()):
        raise SamllmError(f"{outdir}: output folder exists and is not empty (use --resume to continue a run)")
    outdir.mkdir(parents=True, exist_ok=True)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)

    files = find_dataset(dataset, cfg.format, cfg.train_splits)
    train_rows = [row for f in files.train for row in fdata.read_jsonl(f)]
    val_rows = fdata.read_jsonl(files.val) if files.val else []
    prompt_style = _prompt_style(train_rows + val_rows, cfg.prompt_style, files.root)
    if cfg.max_train_samples is not None:
        train_rows = train_rows[: cfg.max_train_samples]
    if cfg.lc_oversample > 1:
        train_rows = [
            r for r in train_rows for _ in range(cfg.lc_oversample if r.get("intention") in (1, 2) else 1)
        ]

    torch.manual_seed(cfg.seed)
    base = load_base(ModelConfig(model=cfg.model, dtype=cfg.dtype, device=cfg.device))
    tok = base.tokenizer
    pad_id = tok.pad_token_id
    train, dropped = fdata.encode_all(tok, train_rows, cfg.max_length)
    val, val_dropped = fdata.encode_all(tok, val_rows[: cfg.eval_samples], cfg.max_length)
    if not train:
        raise SamllmError(f"{files.train[0]}: every sample is longer than max_length={cfg.max_length} tokens")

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
    if cfg.init_adapter and ckpt is None:
        from samllm.finetune.adapter import check_compatible, read_meta

        init_meta = read_meta(Path(cfg.init_adapter))
        # Same base model required; another answer format is allowed (it shares the prompt-reading skills).
        check_compatible(init_meta, Path(cfg.init_adapter), base, None)
        state_init = load_file(str(Path(cfg.init_adapter) / WEIGHTS_NAME))
        set_peft_model_state_dict(model, {k: v.float() for k, v in state_init.items()})
    if cfg.gradient_checkpointing:
        model.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)

    prefix = (
        shared_prefix(tok, train_rows, train)
        if cfg.shared_prefix and not cfg.gradient_checkpointing
        else None
    )
    val_prefix = prefix if prefix is not None and shared_prefix(tok, train_rows, val) == prefix else None
    prefix_t = None if prefix is None else torch.tensor([prefix], device=base.device)
    lengths = np.array([len(e.input_ids) for e in train])
    per_epoch = math.ceil(len(train) / cfg.batch_size)
    n_micro = int(math.ceil(cfg.epochs * per_epoch))
    total = max(1, n_micro // cfg.grad_accum)
    if cfg.max_steps is not None:
        total = min(total, cfg.max_steps)
    micro: list[np.ndarray] = []
    epoch = 0
    while len(micro) < total * cfg.grad_accum:
        micro.extend(fdata.batch_order(lengths, cfg.batch_size, cfg.seed, epoch))
        epoch += 1
    micro = micro[: total * cfg.grad_accum]

    start_step = 0
    wall_before = cpu_before = 0.0
    if ckpt is not None:
        set_peft_model_state_dict(model, load_file(str(ckpt / WEIGHTS_NAME)))
        opt.load_state_dict(torch.load(ckpt / "optimizer.pt", weights_only=True))
        torch.set_rng_state(torch.tensor(state["torch_rng"], dtype=torch.uint8))
        start_step = state["step"]
        wall_before, cpu_before = state["wall_s"], state["cpu_s"]
    peak_before = state.get("peak_rss_mb", 0.0)

    eval_every = cfg.eval_every or max(1, per_epoch // cfg.grad_accum)
    max_new = cfg.eval_max_new_tokens or default_max_new_tokens(cfg.format)
    log_f = open(outdir / LOG_NAME, "a", encoding="utf-8")
    t_wall, t_cpu = time.perf_counter(), time.process_time()

    def elapsed() -> tuple[float, float]:
        return wall_before + time.perf_counter() - t_wall, cpu_before + time.process_time() - t_cpu

    def log(entry: dict) -> None:
        log_f.write(json.dumps(entry) + "\n")
        log_f.flush()

    def checkpoint(step: int) -> None:
        ck_root = outdir / "checkpoints"
        ck_root.mkdir(exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".step-", dir=ck_root))
        _save_adapter(model, tmp, "float32")  # full precision so the resume is exact
        torch.save(opt.state_dict(), tmp / "optimizer.pt")
        w, c = elapsed()
        write_json_atomic(
            tmp / STATE_NAME,
            {
                "step": step,
                "total_steps": total,
                "config": cfg.to_dict(),
                "wall_s": w,
                "cpu_s": c,
                "peak_rss_mb": max(peak_before, _rss_mb()),
                "torch_rng": torch.get_rng_state().tolist(),
            },
        )
        dest = ck_root / f"step-{step:06d}"
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(tmp, dest)
        for old in _checkpoints(outdir)[: -cfg.keep_checkpoints]:
            shutil.rmtree(old, ignore_errors=True)

    def run_eval(step: int) -> dict:
        res = {
            "event": "eval",
            "step": step,
            "val_loss": evaluate_loss(model, val, pad_id, cfg.batch_size, val_prefix),
        }
        if cfg.eval_generate and val_rows:
            res.update(
                evaluate_parse(model, tok, val_rows[: cfg.eval_generate], cfg.format, max_new, cfg.batch_size)
            )
        res["wall_s"], res["cpu_s"] = elapsed()
        log(res)
        return res

    if ckpt is None:
        log(
            {
                "event": "start",
                "config": cfg.to_dict(),
                "train_samples": len(train),
                "dropped_too_long": dropped,
                "val_samples": len(val),
                "total_steps": total,
                "shared_prefix_tokens": len(prefix) if prefix else 0,
                "base_model_hash": base.model_hash,
                **_versions(),
            }
        )
    else:
        log({"event": "resume", "step": start_step, "checkpoint": str(ckpt)})
    device = base.device
    model.train()
    bar = progress_bar(
        f"finetune {cfg.format}",
        total=total,
        unit="step",
        initial=start_step,
        disable=not progress or is_quiet(),
    )
    last_loss = None
    last_eval: dict = {}
    try:
        for step in range(start_step, total):
            lr = lr_at(step, total, cfg)
            for g in opt.param_groups:
                g["lr"] = lr
            batches = micro[step * cfg.grad_accum : (step + 1) * cfg.grad_accum]
            n_tok = sum(
                int((np.array(train[i].labels[1:]) != fdata.IGNORE).sum()) for b in batches for i in b
            )
            loss_sum = 0.0
            for b in batches:
                ids, mask, labels = fdata.collate([train[i] for i in b], pad_id)
                loss, _ = _answer_loss(model, ids.to(device), mask.to(device), labels.to(device), prefix_t)
                (loss / n_tok).backward()
                loss_sum += float(loss.detach())
            gnorm = torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            opt.step()
            opt.zero_grad(set_to_none=True)
            last_loss = loss_sum / n_tok
            bar.update(1)
            bar.set_postfix(loss=f"{last_loss:.4f}")
            done = step + 1
            if done % cfg.log_every == 0 or done == total:
                w, c = elapsed()
                log(
                    {
                        "event": "step",
                        "step": done,
                        "epoch": done * cfg.grad_accum / per_epoch,
                        "loss": last_loss,
                        "lr": lr,
                        "grad_norm": float(gnorm),
                        "tokens": n_tok,
                        "wall_s": w,
                        "cpu_s": c,
                    }
                )
            if done % eval_every == 0 and done != total:
                last_eval = run_eval(done)
            if cfg.checkpoint_every and done % cfg.checkpoint_every == 0 and done != total:
                checkpoint(done)
        last_eval = run_eval(total)
    finally:
        bar.close()

    wall, cpu = elapsed()
    peak = max(peak_before, _rss_mb())
    tmp = Path(tempfile.mkdtemp(prefix=".adapter-", dir=outdir))
    _save_adapter(model, tmp, cfg.save_dtype)
    for name in os.listdir(tmp):
        os.replace(tmp / name, outdir / name)
    tmp.rmdir()
    settings = _dataset_settings(files.root)
    meta = {
        "samllm_adapter_version": META_VERSION,
        "base_model": cfg.model,
        "base_model_id": base.model_id,
        "base_model_hash": base.model_hash,
        "format": cfg.format,
        "format_version": format_version(cfg.format),
        "prompt_style": prompt_style,
        "dataset": {
            "id": files.dataset_id,
            "path": str(files.root),
            "train_files": [str(f) for f in files.train],
            "val_file": str(files.val) if files.val else None,
            "train_samples": len(train),
            "dropped_too_long": dropped,
            "val_samples_scored": len(val),
            "val_dropped_too_long": val_dropped,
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
        "training": {
            "steps": total,
            "epochs": total * cfg.grad_accum / per_epoch,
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
            "device": device,
            "command": command,
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            **_versions(),
        },
        "adapter_dtype": cfg.save_dtype,
        "adapter_sha256": adapter_sha256(outdir),
        "adapter_bytes": (outdir / WEIGHTS_NAME).stat().st_size,
    }
    from samllm.finetune.card import AdapterCard

    AdapterCard.from_dict(meta, str(outdir / META_NAME)).save(
        outdir
    )  # typed and checked before it is written
    (outdir / "README.md").write_text(model_card(meta))
    log({"event": "done", "wall_s": wall, "cpu_s": cpu, "peak_rss_mb": peak})
    log_f.close()
    return meta


def model_card(meta: dict) -> str:
    """A short Markdown model card from the adapter metadata."""
    c, t, d = meta["config"], meta["training"], meta["dataset"]
    lines = [
        f"# samllm LoRA adapter ({meta['format']} answers)",
        "",
        f"- Base model: `{meta['base_model_id']}` (`{meta['base_model']}`), hash `{meta['base_model_hash']}`",
        f"- Answer format: `{meta['format']}` version {meta.get('format_version')}; prompt style "
        f"`{meta.get('prompt_style') or 'samllm'}`",
        f"- LoRA: r={c['rank']}, alpha={c['alpha']}, dropout={c['dropout']}, targets {', '.join(c['targets'])}; "
        f"weights stored as {meta['adapter_dtype']} ({meta['adapter_bytes'] / 1e6:.1f} MB)",
        f"- Data: `{d['path']}` (id `{d['id'][:23]}...`), {d['train_samples']} training samples "
        f"({d['dropped_too_long']} dropped as longer than {c['max_length']} tokens)"
        + (
            f"; lane changes sampled {', '.join(f'{o:g}' for o in d['sample_config']['lc_offsets'])} s before the "
            f"crossing"
            if d.get("sample_config", {}).get("lc_offsets")
            else ""
        )
        + (f"; recordings: {d['simulation']}" if d.get("simulation") else ""),
        f"- Training: {t['steps']} steps ({t['epochs']:.2f} epochs), batch {c['batch_size']} x accumulation "
        f"{c['grad_accum']}, lr {c['lr']} ({c['schedule']}), seed {c['seed']}, {t['dtype']} on {t['device']}",
        f"- Cost: {t['wall_s'] / 3600:.2f} h wall, {t['cpu_hours']:.2f} CPU-hours, peak RSS {t['peak_rss_mb']:.0f} MB, "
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
