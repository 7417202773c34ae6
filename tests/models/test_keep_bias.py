"""The keep-lane bias of the answer grammar (AnswerGrammar keep_bias): where the thought's "Potential
behavior" line begins, the keep-lane behaviours' first tokens get the bias; nowhere else; 0 changes
nothing; every decoder applies it the same way."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")

from llm_fixtures import HEAD, FromHead, sample_row  # noqa: E402

from samllm.errors import SamllmError  # noqa: E402
from samllm.models import TINY_MODEL, ModelConfig, load_base  # noqa: E402
from samllm.models.generate import PLAIN, Speedups, generate  # noqa: E402
from samllm.models.grammar import AnswerGrammar  # noqa: E402
from samllm.prompts import build_prompt_messages  # noqa: E402


@pytest.fixture(scope="module")
def tiny():
    m = load_base(ModelConfig(TINY_MODEL, dtype="float32"))
    m.tokenizer.padding_side = "left"
    return m


def first_word(tok, text: str) -> str:
    return text[len(HEAD) :].split()[0] if len(text) > len(HEAD) else ""


def test_the_bias_lands_on_the_keep_behaviours_first_tokens_only(tiny):
    tok = tiny.tokenizer
    g = AnswerGrammar(tok, "sam_ca", keep_bias=3.5)
    kind, (ids, value) = g.action(HEAD)
    assert kind == "bias" and value == 3.5
    # SmolLM2's BPE writes " Following" as one token but " Normal" as " " + "Normal": the first tokens of
    # the canonical keep paths; the lane changes start " Change" / " Irregular"
    assert {tok.decode([i]) for i in ids.tolist()} == {" ", " Following"}
    assert g.action(HEAD + " ")[0] == "free"  # the lone space took the bias already: once per answer
    assert {tok.decode([i]) for i in g.decision_tokens(False).tolist()} == {"Normal", "Fo"}  # "Fo"+"llowing"
    # nowhere else: inside the features line, inside the behaviour, at the intention digit
    for text in (
        "Thought:\n- Notable features: Ahead is free",
        HEAD + " Normal",
        HEAD + ' Change to the left lane\nFinal Answer:\n- Intention: "',
        "Thought:\n- Notable features: x\n- Potential behavior: a\n- Potential behavior:",
    ):
        assert g.action(text)[0] != "bias", text
    off = AnswerGrammar(tok, "sam_ca")
    assert off.action(HEAD) == ("free", None)


@pytest.mark.parametrize("bad", [25.0, -21.0, float("nan")])
def test_a_bias_out_of_range_is_refused(tiny, bad):
    with pytest.raises(SamllmError, match="keep_bias must be within"):
        AnswerGrammar(tiny.tokenizer, "sam_ca", keep_bias=bad)


def _answers(tiny, bias: float, speed=PLAIN, n: int = 6):
    prompts = [build_prompt_messages(sample_row(i, i % 3, seed=i), "sam_ca") for i in range(n)]
    con = FromHead(tiny.tokenizer, AnswerGrammar(tiny.tokenizer, "sam_ca", keep_bias=bias))
    return generate(
        tiny.model, tiny.tokenizer, prompts, max_new_tokens=30, batch_size=3, constraint=con, speedups=speed
    )


def test_the_decoders_follow_the_bias(tiny):
    """Random weights choose no keep word on their own; +20 makes every row's behaviour start with one,
    with every speed option alike; -20 keeps them out; 0 is the unbiased grammar, byte for byte."""
    tok = tiny.tokenizer
    plain = _answers(tiny, 0.0)
    assert all(g.text.startswith(HEAD) for g in plain)
    assert not any(first_word(tok, g.text) in ("Normal", "Following") for g in plain)
    up = _answers(tiny, 20.0)
    assert all(first_word(tok, g.text) in ("Normal", "Following") for g in up)
    for speed in (Speedups(), dataclasses.replace(PLAIN, drafts=True, fast_forward=True)):
        assert [g.token_ids for g in _answers(tiny, 20.0, speed)] == [g.token_ids for g in up]
    down = _answers(tiny, -20.0)
    assert not any(first_word(tok, g.text) in ("Normal", "Following") for g in down)
    unbiased = generate(
        tiny.model,
        tiny.tokenizer,
        [build_prompt_messages(sample_row(i, i % 3, seed=i), "sam_ca") for i in range(6)],
        max_new_tokens=30,
        batch_size=3,
        constraint=FromHead(tok, AnswerGrammar(tok, "sam_ca")),
        speedups=PLAIN,
    )
    assert [g.token_ids for g in unbiased] == [g.token_ids for g in plain]


def test_the_transformers_processor_and_llamacpp_choice_apply_it_too(tiny):
    import torch

    from samllm.models.llamacpp import _choose

    g = AnswerGrammar(tiny.tokenizer, "sam_ca", keep_bias=20.0)
    act = g.action(HEAD)
    ids = act[1][0]
    logits = np.zeros(len(tiny.tokenizer), dtype=np.float32)
    logits[7] = 5.0
    assert int(_choose(act, logits, False, 1.0, 1.0, 0, 0)) in ids.tolist()
    assert logits[ids.numpy()].max() == 0.0  # the caller's logits are not changed
    proc = g.processor(width=0)
    head_ids = torch.tensor([tiny.tokenizer(HEAD, add_special_tokens=False).input_ids])
    scores = torch.zeros((1, len(tiny.tokenizer)))
    out = proc(head_ids, scores.clone())
    assert int(out.argmax()) in ids.tolist() and float(out[0, ids].min()) == 20.0


def test_the_predictor_refuses_a_bias_without_the_grammar(tiny):
    from samllm.predictors.llm import LLMPredictor

    with pytest.raises(SamllmError, match="needs constrain"):
        LLMPredictor(
            adapter="none", model=TINY_MODEL, format="sam_ca", dtype="float32", constrain=False, keep_bias=1.0
        )
