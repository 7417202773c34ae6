"""Training checkpoints (adapter in float32, optimizer, trainer state with the torch RNG) for an exact resume.

A checkpoint is the folder `checkpoints/step-NNNNNN/`, written whole through `samllm.store.atomic.atomic_dir`
(a temporary folder renamed into place), so an interrupted save never leaves a half checkpoint that a
resume would pick up.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import tempfile
from pathlib import Path
from typing import Any

from samllm.errors import SamllmError
from samllm.finetune.adapter import WEIGHTS_NAME, write_json_atomic
from samllm.finetune.config import FinetuneConfig
from samllm.store.atomic import atomic_dir

STATE_NAME = "trainer_state.json"
OPTIMIZER_NAME = "optimizer.pt"
CHECKPOINTS = "checkpoints"


def checkpoints(outdir: Path) -> list[Path]:
    """The checkpoint folders of a run, oldest first."""
    ck = Path(outdir) / CHECKPOINTS
    return sorted(ck.glob("step-*")) if ck.is_dir() else []


def rss_mb() -> float:
    """Peak resident memory of this process so far (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def resume_point(
    outdir: Path, cfg: FinetuneConfig, resume: bool
) -> tuple[FinetuneConfig, Path | None, dict[str, Any]]:
    """(the configuration to train with, the newest checkpoint or None, its trainer state or {}).

    On resume the checkpoint's configuration is used, except `threads` (a machine setting).

    Raises:
        SamllmError: --resume without a checkpoint, or a fresh run into a non-empty folder.
    """
    if resume:
        cks = checkpoints(outdir)
        if not cks:
            raise SamllmError(f"{outdir}: --resume given but no checkpoints/step-* folder to resume from")
        ckpt = cks[-1]
        state = json.loads((ckpt / STATE_NAME).read_text())
        threads = cfg.threads
        cfg = FinetuneConfig.from_dict(state["config"])
        cfg.threads = threads
        return cfg, ckpt, state
    if outdir.exists() and any(outdir.iterdir()):
        raise SamllmError(f"{outdir}: output folder exists and is not empty (use --resume to continue a run)")
    return cfg, None, {}


def save_adapter(model, folder: Path, dtype_name: str) -> None:
    """Adapter weights (cast to `dtype_name`, e.g. "float32") + adapter_config.json into `folder`."""
    import torch
    from peft import get_peft_model_state_dict
    from safetensors.torch import save_file

    state = get_peft_model_state_dict(model)
    dtype = getattr(torch, dtype_name)
    state = {k: v.detach().to("cpu", dtype).contiguous() for k, v in state.items()}
    save_file(state, str(folder / WEIGHTS_NAME), metadata={"format": "pt"})
    model.peft_config["default"].save_pretrained(str(folder))


def save_checkpoint(outdir: Path, step: int, model, opt, state: dict[str, Any], keep: int) -> Path:
    """Write `checkpoints/step-NNNNNN/` (weights in float32 so the resume is exact, optimizer, `state`
    plus the torch RNG) and remove all but the newest `keep` checkpoints. Returns the folder."""
    import torch

    dest = Path(outdir) / CHECKPOINTS / f"step-{step:06d}"
    with atomic_dir(dest) as tmp:
        save_adapter(model, tmp, "float32")
        torch.save(opt.state_dict(), tmp / OPTIMIZER_NAME)
        write_json_atomic(tmp / STATE_NAME, {**state, "torch_rng": torch.get_rng_state().tolist()})
    for old in checkpoints(outdir)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return dest


def restore(ckpt: Path, model, opt, state: dict[str, Any]) -> tuple[int, float, float]:
    """Load a checkpoint's weights, optimizer and torch RNG; returns (step, wall s, CPU s) done before."""
    import torch
    from peft import set_peft_model_state_dict
    from safetensors.torch import load_file

    set_peft_model_state_dict(model, load_file(str(ckpt / WEIGHTS_NAME)))
    opt.load_state_dict(torch.load(ckpt / OPTIMIZER_NAME, weights_only=True))
    torch.set_rng_state(torch.tensor(state["torch_rng"], dtype=torch.uint8))
    return state["step"], state["wall_s"], state["cpu_s"]


def install_adapter(model, outdir: Path, dtype_name: str) -> None:
    """The final adapter files into `outdir` (beside the log and the checkpoints): written into a
    temporary folder first, then each renamed into place, so no reader sees a half-written file."""
    tmp = Path(tempfile.mkdtemp(prefix=".adapter-", dir=outdir))
    save_adapter(model, tmp, dtype_name)
    for name in os.listdir(tmp):
        os.replace(tmp / name, outdir / name)
    tmp.rmdir()
