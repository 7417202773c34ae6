"""The LLM predictor: batched greedy generation with a LoRA adapter, validated answers, intention
probabilities from the logits.

Validation is a bounded retry: an answer that `samllm.prompts.parse_answer` rejects is regenerated up to
`retries` times by seeded sampling; the number of attempts and the parse status are recorded in every
Prediction. When no attempt parses, `parse_ok` is False, the reason is kept, the intention is None and the
trajectory falls back to constant velocity, so the failure is counted, never hidden.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from samllm.errors import SamllmError
from samllm.models.grammar import AnswerGrammar
from samllm.predictors.base import Prediction, Predictor
from samllm.predictors.features import current_state

#: Where the intention digit sits in an answer (the grammar of schemas/answer_grammar.md).
INTENTION_RE = re.compile(r"Intention\W{0,4}([012])")


def default_adapter(fmt: str | None = "sam") -> Path | None:
    """The shipped adapter for `fmt` (None: the default one, samllm.adapters.DEFAULT):
    $SAMLLM_ADAPTERS/<name>, else the installed package data `samllm.adapters/<name>` (the repository's
    adapters/ in a checkout)."""
    from importlib.resources import files

    from samllm.adapters import DEFAULT

    name = DEFAULT if fmt is None else f"smollm2-135m-{fmt}"
    roots = [Path(os.environ["SAMLLM_ADAPTERS"])] if os.environ.get("SAMLLM_ADAPTERS") else []
    roots.append(Path(str(files("samllm.adapters"))))
    for root in roots:
        if (root / name / "samllm_adapter.json").is_file():
            return root / name
    return None


def intention_probs(tokenizer, gen, text: str, digit_ids: list[int]) -> list[float] | None:
    """Softmax over the logits of "0"/"1"/"2" at the step where the intention digit was generated."""
    from samllm.models.generate import token_char_spans

    m = INTENTION_RE.search(text)
    if m is None or gen.probe_logits.shape[1] != 3:
        return None
    pos = m.start(1)
    for step, (a, b) in enumerate(token_char_spans(tokenizer, gen.token_ids)):
        if a <= pos < b:
            if gen.token_ids[step] not in digit_ids:
                return None  # the digit came merged into a longer token: its alternatives are not 0/1/2
            z = gen.probe_logits[step].astype(np.float64)
            p = np.exp(z - z.max())
            return (p / p.sum()).tolist()
    return None


def quantize_int8(model):
    """torch dynamic int8 quantisation of the Linear layers, with one scale per output channel, except the
    output head (its 49k logits decide every token; per-tensor int8 of all layers, head included, left 12 of
    16 answers unparsable on SmolLM2-135M, bench/RESULTS.md)."""
    import torch
    from torch.ao.quantization import per_channel_dynamic_qconfig

    head = model.get_output_embeddings()
    spec = {
        name: per_channel_dynamic_qconfig
        for name, module in model.named_modules()
        if isinstance(module, torch.nn.Linear) and module is not head
    }
    return torch.ao.quantization.quantize_dynamic(model, spec, dtype=torch.qint8)


#: Decoder backends: samllm's own torch decoder, or llama.cpp on a GGUF export (samllm.models.llamacpp).
BACKENDS = ("torch", "llamacpp")


def _backend_options(backend: str, gguf_type: str, dtype: str, device: str, quantize) -> tuple[str, str]:
    """(dtype, device) once the backend is checked: llama.cpp runs on the CPU from float32 weights."""
    from samllm.models.gguf_export import QTYPES

    if backend not in BACKENDS:
        raise SamllmError(f"unknown decoder backend {backend!r}: use {' or '.join(BACKENDS)}")
    if gguf_type not in QTYPES:
        raise SamllmError(f"unknown GGUF weight type {gguf_type!r}: use {' or '.join(QTYPES)}")
    if backend == "torch":
        return dtype, device
    if device not in ("auto", "cpu"):
        raise SamllmError(f"--backend llamacpp runs on the CPU only, not on device {device!r}")
    if dtype not in ("auto", "float32"):
        raise SamllmError(
            f"--backend llamacpp exports float32 weights (--gguf-type sets its types), not dtype {dtype!r}"
        )
    if quantize:
        raise SamllmError("--quantize is torch's int8; with --backend llamacpp use --gguf-type q8_0")
    return "float32", "cpu"


def _quantize_options(quantize: str | None, dtype: str, device: str) -> tuple[str | None, str, str]:
    """(quantize, dtype, device) once `quantize` is checked: "none" is None; int8 is float32 on the CPU."""
    if quantize not in (None, "none", "int8"):
        raise SamllmError(f"unknown quantisation {quantize!r}: use int8 or none")
    quantize = None if quantize == "none" else quantize
    if quantize == "int8":
        # dynamic int8 kernels exist for float32 CPU weights only
        if device not in ("auto", "cpu"):
            raise SamllmError(f"--quantize int8 runs on the CPU only, not on device {device!r}")
        if dtype not in ("auto", "float32"):
            raise SamllmError(f"--quantize int8 needs float32 weights, not dtype {dtype!r}")
        dtype, device = "float32", "cpu"
    return quantize, dtype, device


class LLMPredictor(Predictor):
    """LoRA-adapted causal LM answering in one of the formats "sam", "lc4", "lc20".

    Args:
        adapter: adapter folder (default: the shipped adapter for `format`); "none" for the bare base model.
        model: base model (default: the one recorded in the adapter).
        format: answer format (default: the adapter's).
        dtype, device: as in ModelConfig ("auto": CUDA/bf16 when present).
        batch_size: prompts generated together (left padding, KV cache).
        max_new_tokens: generation budget per answer (default per format).
        retries: extra sampled attempts for an answer that does not parse (0 = greedy only).
        merge: merge the LoRA weights into the base for faster generation.
        threads: torch CPU threads (None: torch's default).
        constrain: force the answer grammar's fixed text and exactly the format's number of trajectory points
            (samllm.models.grammar).
        keep_bias: logits added to keeping the lane where the answer's thought decides between keeping and
            changing (AnswerGrammar's keep_bias; needs `constrain`); 0: the adapter's own answers.
        prompt_style: wording of the scene (default: the adapter's, samllm for adapters that record none);
            one other than the adapter's is refused.
        speedups, **speed: the exact decoding optimisations (samllm.models.generate.Speedups: a whole
            Speedups, and/or its fields by name, e.g. prefix_cache=False; greedy answers are the same with
            and without them); `sort_by_length` also orders a whole replay's queries by prompt length
            (`batch_order`), and the drafts table lives as long as the predictor (later queries draft from
            earlier answers).
        quantize: None, or "int8": torch dynamic int8 quantisation of the Linear layers but the output head,
            one scale per output channel (CPU, float32 weights; approximate: answers can change, see
            bench/RESULTS.md).
        backend: "torch" (samllm's decoder) or "llamacpp": the same decoding (grammar, probes, retries,
            prefix cache, sorted batches; no drafts) with the forward passes run by llama.cpp on a GGUF
            export of the merged model, cached under samllm's cache folder (samllm.models.llamacpp; needs
            llama-cpp-python, CPU only).
        gguf_type: weights of that export: "f32" (the same weights) or "q8_0" (8-bit blocks; approximate).
    """

    name = "llm"

    def __init__(
        self,
        adapter: str | Path | None = None,
        model: str | None = None,
        format: str | None = None,
        dtype: str = "auto",
        device: str = "auto",
        batch_size: int = 8,
        max_new_tokens: int | None = None,
        retries: int = 2,
        merge: bool = True,
        threads: int | None = None,
        seed: int = 0,
        constrain: bool = True,
        keep_bias: float = 0.0,
        prompt_style: str | None = None,
        quantize: str | None = None,
        backend: str = "torch",
        gguf_type: str = "f32",
        speedups=None,
        **speed: bool,
    ):
        from samllm.extras import require

        require("llm", "the llm predictor")
        from samllm.finetune.config import default_max_new_tokens

        quantize, dtype, device = _quantize_options(quantize, dtype, device)
        dtype, device = _backend_options(backend, gguf_type, dtype, device, quantize)
        if backend == "llamacpp":
            from samllm.models.llamacpp import _lib

            _lib()  # a missing llama-cpp-python is said before the model loads
            merge = True  # llama.cpp runs the merged weights
        if threads:
            import torch

            torch.set_num_threads(threads)
        adapter, format = self._load(adapter, model, format, dtype, device, merge)
        self.format = format
        trained = self.meta.get("prompt_style") or "samllm"
        if prompt_style is not None and self.meta and prompt_style != trained:
            raise SamllmError(f"adapter {adapter} was trained on {trained!r} prompts, not {prompt_style!r}")
        self.prompt_style = prompt_style or trained
        self.adapter = None if str(adapter) == "none" else Path(adapter)
        self.batch_size = batch_size
        self.max_new_tokens = max_new_tokens or default_max_new_tokens(format)
        self.retries = retries
        self.seed = seed
        self.merge = merge
        if keep_bias and not constrain:
            raise SamllmError("keep_bias is applied by the answer grammar: it needs constrain (--constrain)")
        self.keep_bias = float(keep_bias)
        self._setup_decoding(format, constrain)
        import dataclasses

        from samllm.models.speedups import Speedups

        unknown = sorted(set(speed) - set(Speedups.names()))
        if unknown:
            raise TypeError(
                f"LLMPredictor got unknown option(s) {', '.join(unknown)}; the speed options are "
                + ", ".join(Speedups.names())
            )
        self._setup_speedups(dataclasses.replace(speedups or Speedups(), **speed), quantize)
        self.backend, self.gguf_type = backend, gguf_type
        self.gguf_path: Path | None = None
        self.lcpp: Any = None  # samllm.models.llamacpp.LlamaCppModel with --backend llamacpp
        if backend == "llamacpp":
            self._setup_llamacpp(threads)

    def _load(self, adapter, model, format, dtype, device, merge) -> tuple[str | Path, str]:
        """Load the adapter (default: the shipped one for `format`) or, for "none", the bare base model into
        `loaded` and `meta`: (adapter, format), the format the adapter's when none is given."""
        from samllm.finetune.adapter import load_adapter
        from samllm.models import ModelConfig, load_base

        if adapter is None:
            adapter = default_adapter(format)
            if adapter is None:
                raise SamllmError(
                    f"no shipped adapter for format {format or 'default'!r}; pass --adapter FOLDER "
                    "(or 'none' for the bare base model)"
                )
        self.meta: dict = {}
        if str(adapter) == "none":
            if format is None:
                raise SamllmError("the bare base model needs an explicit answer format")
            self.loaded = load_base(
                ModelConfig(model=model or ModelConfig().model, dtype=dtype, device=device)
            )
        else:
            mcfg = ModelConfig(model=model, dtype=dtype, device=device) if model else None
            if mcfg is None:
                from samllm.finetune.adapter import read_meta

                mcfg = ModelConfig(model=read_meta(Path(adapter))["base_model"], dtype=dtype, device=device)
            self.loaded, self.meta = load_adapter(adapter, model=mcfg, expected_format=format, merge=merge)
            format = format or self.meta["format"]
        return adapter, format

    def _setup_decoding(self, format, constrain: bool) -> None:
        """The tokenizer (left padding), the intention digits' token ids, the answer grid, the SAM variant
        and the answer grammar."""
        tok = self.loaded.tokenizer
        tok.padding_side = "left"
        self.digit_ids = [tok.convert_tokens_to_ids(d) for d in "012"]
        if any(i is None or i == tok.unk_token_id for i in self.digit_ids):
            self.digit_ids = [tok(d, add_special_tokens=False).input_ids[-1] for d in "012"]
        from samllm import sam
        from samllm.finetune.adapter import card_grid, card_sam_model

        # An adapter's answers are decoded on the grid and with the SAM variant of its training samples;
        # the bare base model adapts to the samples' grid (its system prompt states the grid).
        self.trained_grid = card_grid(self.meta) if self.meta else None
        self.grid = self.trained_grid or self.grid
        self.sam_model = card_sam_model(self.meta) if self.meta else sam.DEFAULT_MODEL
        self.t = self.grid.traj_times()
        self.constraint = AnswerGrammar(tok, format, self.keep_bias) if constrain else None

    def _setup_speedups(self, speedups, quantize) -> None:
        """The exact decoding optimisations, the prefix cache and drafts table, and int8 quantisation of the
        model if asked."""
        from samllm.models.drafts import NgramDrafts
        from samllm.models.generate import PrefixCache

        self.speedups = speedups
        self.prefix_cache = PrefixCache()  # the system prompt's key/values, computed once per predictor
        self.drafts = NgramDrafts()  # the answers written so far, that later answers draft from
        self.quantize = quantize
        if quantize == "int8":
            import warnings

            with (
                warnings.catch_warnings()
            ):  # torch.ao.quantization is deprecated for torchao, not installed here
                warnings.simplefilter("ignore")
                self.loaded.model = quantize_int8(self.loaded.model)

    def _setup_llamacpp(self, threads: int | None) -> None:
        """Export the merged model to GGUF once (cached by base model, adapter and weight type) and load it
        into a llama.cpp context for `batch_size` rows."""
        import torch

        from samllm.models.gguf_export import cached_export
        from samllm.models.llamacpp import LlamaCppModel

        path = cached_export(self.loaded, self.meta.get("adapter_sha256") or "none", self.gguf_type)
        budget = 1536 + self.max_new_tokens  # prompt (about 700 tokens on SAM prompts) and answer
        self.lcpp = LlamaCppModel(
            path, self.batch_size, budget, threads or torch.get_num_threads(), kv_f32=self.gguf_type == "f32"
        )
        self.gguf_path = path

    def describe(self) -> dict:
        return {
            "predictor": self.name,
            "model": self.loaded.model_id,
            "model_hash": self.loaded.model_hash,
            "adapter": str(self.adapter) if self.adapter else None,
            "adapter_sha256": self.meta.get("adapter_sha256"),
            "format": self.format,
            "format_version": self.meta.get("format_version"),
            "prompt_style": self.prompt_style,
            "time_grid": self.grid.to_dict(),
            "sam_model": self.sam_model,
            "config": {
                "batch_size": self.batch_size,
                "max_new_tokens": self.max_new_tokens,
                "retries": self.retries,
                "merge": self.merge,
                "dtype": self.loaded.dtype,
                "device": self.loaded.device,
                "decoding": "greedy, sampled retries (T=0.7, top-p 0.95)",
                "point_count_constraint": self.constraint is not None,
                "answer_grammar": self.constraint is not None,
                "keep_bias": self.keep_bias,
                **self.speedups.describe(),
                "quantize": self.quantize,
                "backend": self.backend,
                **({"gguf_type": self.gguf_type} if self.backend == "llamacpp" else {}),
            },
        }

    def batch_order(self, samples: list[dict]) -> list[int] | None:
        """Indices of `samples` sorted by prompt length in tokens (stable), so callers that split a long run
        into predictor calls (replay, run_predict) batch prompts of similar length; None without `sort`."""
        if not self.speedups.sort_by_length:
            return None
        from samllm.models.generate import render_prompt
        from samllm.prompts import build_prompt_messages

        tok = self.loaded.tokenizer
        lengths = [
            len(
                tok(
                    render_prompt(tok, build_prompt_messages(r, self.format, self.prompt_style, self.grid)),
                    add_special_tokens=False,
                ).input_ids
            )
            for r in samples
        ]
        return np.argsort(lengths, kind="stable").tolist()

    def _generate(self, *args, **kwargs):
        """The decoder of this predictor's backend, with its speed options."""
        if self.lcpp is not None:
            from samllm.models.llamacpp import generate_llamacpp

            return generate_llamacpp(
                self.lcpp,
                *args,
                prefix_cache=self.prefix_cache,
                use_prefix=self.speedups.prefix_cache,
                sort_by_length=self.speedups.sort_by_length,
                drafts=self.drafts if self.speedups.drafts else None,
                **kwargs,
            )
        from samllm.models.generate import generate

        return generate(
            self.loaded.model,
            *args,
            speedups=self.speedups,
            prefix_cache=self.prefix_cache,
            drafts=self.drafts,
            **kwargs,
        )

    def predict(self, samples: list[dict]) -> list[Prediction]:
        from samllm.prompts import build_prompt_messages, parse_answer

        tok = self.loaded.tokenizer
        prompts = [build_prompt_messages(r, self.format, self.prompt_style, self.grid) for r in samples]
        gens = self._generate(
            tok,
            prompts,
            max_new_tokens=self.max_new_tokens,
            batch_size=self.batch_size,
            probe_ids=self.digit_ids,
            constraint=self.constraint,
        )
        parsed = [parse_answer(g.text, self.format, grid=self.grid) for g in gens]
        latency = [g.latency_s for g in gens]
        attempts = [1] * len(samples)
        for k in range(self.retries):
            bad = [i for i, p in enumerate(parsed) if not p.ok]
            if not bad:
                break
            again = self._generate(
                tok,
                [prompts[i] for i in bad],
                max_new_tokens=self.max_new_tokens,
                batch_size=self.batch_size,
                probe_ids=self.digit_ids,
                do_sample=True,
                constraint=self.constraint,
                seed=self.seed + 1000 * (k + 1),
            )
            for i, g in zip(bad, again, strict=True):
                latency[i] += g.latency_s
                attempts[i] += 1
                p = parse_answer(g.text, self.format, grid=self.grid)
                if p.ok:
                    gens[i], parsed[i] = g, p
        return [
            self._prediction(r, g, p, lat, n)
            for r, g, p, lat, n in zip(samples, gens, parsed, latency, attempts, strict=True)
        ]

    def _prediction(self, row: dict, gen, parsed, latency: float, attempts: int) -> Prediction:
        from samllm.prompts import trajectory_at
        from samllm.prompts.parse import absolute_points

        vx, vy, ax, _ = current_state(row)
        sid = str(row.get("sample_id"))
        common = dict(
            sample_id=sid,
            thought=parsed.thought,
            raw_text=gen.text,
            tokens=len(gen.token_ids),
            latency_s=latency,
            attempts=attempts,
            traj_t=self.t.copy(),
            probs=intention_probs(self.loaded.tokenizer, gen, gen.text, self.digit_ids),
        )
        if not parsed.ok:
            xy = np.column_stack([vx * self.t, vy * self.t])  # constant-velocity fallback, flagged below
            return Prediction(
                intention=None,
                representation="points",
                sam_params=None,
                points=None,
                traj_xy=xy,
                parse_ok=False,
                parse_reason=parsed.reason,
                **common,
            )
        xy = np.asarray(trajectory_at(parsed, self.t, vx, model=self.sam_model, ax0=ax), float).reshape(-1, 2)
        rep = "sam" if parsed.sam_params is not None else "points"
        points = absolute_points(parsed, vx, ax)
        return Prediction(
            intention=parsed.intention,
            representation=rep,
            sam_params=parsed.sam_params,
            points=points,
            traj_xy=xy,
            parse_ok=True,
            parse_reason=None,
            **common,
        )


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0
