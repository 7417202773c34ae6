"""`Speedups`: the one declaration of the decoder's exact speed options (name, default, help), read by
the decoder (samllm.models.generate), LLMPredictor, the CLI (cli/speed_options.py) and describe(). It
imports nothing heavy, so the CLI builds its options without importing torch."""

from __future__ import annotations

import dataclasses
from typing import Any


def _speedup(help: str) -> Any:
    return dataclasses.field(default=True, metadata={"help": help})


@dataclasses.dataclass(frozen=True)
class Speedups:
    """Which exact optimisations `generate` uses; `PLAIN` (all off) is the reference decoder.

    The one declaration of the decoding speed options: each field's metadata gives its command-line help
    (the flag is --<name>/--no-<name>, cli/speed_options.py), LLMPredictor takes the fields as keyword
    arguments, and `describe()` records them under the same names.

    Attributes:
        prefix_cache: start every batch from the cached key/values of the prompts' shared prefix (the part
            of the rendered prompt up to the user message), prefilling only the rest.
        fast_forward: append the tokens the constraint forces without a choice and process a run of them in
            one forward pass (needs a constraint that forces, e.g. samllm.models.grammar.AnswerGrammar).
        sort_by_length: batch the prompts sorted by token length (less padding); without it, batches in
            input order.
        buffer_cache: keep each batch's key/values in one buffer allocated for the whole answer and hand the
            attention views of it (`BufferLayer`), instead of concatenating the cache at every step (17 % of a
            decoding step's CPU time on SmolLM2-135M). The attention sees the same values and shapes.
        pack_weights: on the CPU in bfloat16, reorder the Linear weights for oneDNN once instead of at
            every call (samllm.models.packing: bit-identical outputs, checked per layer shape).
        packed_gqa: attention over several new tokens without copying the KV cache to every query head
            (samllm.models.attention; the same attention up to float rounding).
        drafts: speculative decoding with n-gram drafts from the answers already written
            (samllm.models.drafts): a row's likely next tokens go through the model with its chosen one and
            the longest prefix the model agrees with is kept, so one pass often writes several tokens.
        drop_finished: with the buffer cache, take finished rows out of the batch's cache and mask once they
            are a quarter of it, instead of running them as padding in every later pass (28 % of a batch's
            row slots on SAM prompts at batch 8).
    """

    prefix_cache: bool = _speedup(
        "compute the system prompt's key/values once and start every batch from them (exact: same answers)."
    )
    fast_forward: bool = _speedup(
        "append the answer grammar's fixed text without sampling, one forward pass per run of it (exact; "
        "needs --constrain)."
    )
    sort_by_length: bool = _speedup(
        "batch prompts of similar token length (less padding), results in input order (exact)."
    )
    buffer_cache: bool = _speedup(
        "keep a batch's key/values in one buffer allocated for the whole answer instead of growing the "
        "cache at every token (exact)."
    )
    pack_weights: bool = _speedup(
        "on the CPU in bfloat16, reorder the Linear weights for oneDNN once, not at every call (exact: "
        "bit-identical outputs; skipped on CPUs without oneDNN's bf16 path, e.g. AVX2-only ones)."
    )
    packed_gqa: bool = _speedup(
        "attention over several new tokens on the key/value heads as they are, instead of copying the "
        "cache to every query head (exact up to float rounding)."
    )
    drafts: bool = _speedup(
        "speculative decoding: draft the next tokens from the answers already written and keep those the "
        "model itself chooses, several tokens per pass (exact)."
    )
    drop_finished: bool = _speedup(
        "with --buffer-cache, take finished answers out of the batch instead of carrying them along as "
        "padding (exact)."
    )

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def help(cls, name: str) -> str:
        return next(f.metadata["help"] for f in dataclasses.fields(cls) if f.name == name)

    def describe(self) -> dict[str, bool]:
        """Every option by its name (what replay metadata and adapter cards record)."""
        return dataclasses.asdict(self)


PLAIN = Speedups(**dict.fromkeys(Speedups.names(), False))
