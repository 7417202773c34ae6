"""Speculative decoding with n-gram drafts and packed grouped-query attention (issue 15): the drafts table
proposes what followed before, the decoder keeps only what the model itself chooses (so answers are the
plain decoder's whether drafts are right, wrong or absent), and the packed attention computes the same
attention as transformers' SDPA. Timing is measured in bench/llm.py, never here."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from samllm.models.drafts import NgramDrafts


def test_drafts_propose_what_followed_the_longest_known_ngram():
    d = NgramDrafts(orders=(3, 2), max_draft=4)
    seq = [1, 2, 3, 4, 5, 6, 7]
    d.update(d.track(seq))
    assert d.propose([9, 2, 3]) == [4, 5, 6, 7]  # 2-gram (2, 3), then chained
    assert d.propose([1, 2, 3], limit=2) == [4, 5]
    assert d.propose([8, 8]) == [] and d.propose([]) == []
    assert d.propose([6, 7]) == []  # the last n-gram has no successor yet
    seq.append(1)  # a live sequence: indexed from where the last update stopped
    d.update(0)
    assert d.propose([6, 7]) == [1]  # (7, 1) has no successor yet either
    seq.append(2)
    d.finish(0)  # the rest indexed, the sequence itself let go
    assert d.propose([7, 1]) == [2, 3, 4, 5] and d._seqs[0] == []


def test_an_ambiguous_continuation_ends_the_draft():
    d = NgramDrafts(orders=(2,), max_draft=8, min_share=0.6)
    for tail in ([10, 11], [20, 21], [10, 11]):
        d.update(d.track([1, 2, 3, *tail]))
    assert d.propose([1, 2]) == [3, 10, 11]  # 10 followed (2, 3) twice out of three: 0.67 >= 0.6
    strict = NgramDrafts(orders=(2,), min_share=0.7)
    for tail in ([10, 11], [20, 21], [10, 11]):
        strict.update(strict.track([1, 2, 3, *tail]))
    assert strict.propose([1, 2]) == [3]


def test_the_table_is_bounded_and_orders_are_checked():
    d = NgramDrafts(orders=(2,), max_tokens=10)
    first = list(range(20))
    d.update(d.track(first))
    d.track([100, 101, 102])  # past max_tokens: cleared, the new sequence is the only one
    assert d.propose([3, 4]) == []
    d.update(0)  # an id from before the clear is ignored, not an error
    with pytest.raises(ValueError, match="orders"):
        NgramDrafts(orders=())


torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from llm_fixtures import sample_row  # noqa: E402

from samllm.models import TINY_MODEL, ModelConfig, load_base  # noqa: E402
from samllm.models.generate import PLAIN, Speedups, generate  # noqa: E402
from samllm.models.grammar import AnswerGrammar  # noqa: E402
from samllm.prompts import build_prompt_messages  # noqa: E402


@pytest.fixture(scope="module")
def tiny():
    m = load_base(ModelConfig(TINY_MODEL, dtype="float32"))
    m.tokenizer.padding_side = "left"
    return m


def _prompts(n: int, fmt: str = "sam") -> list:
    return [build_prompt_messages(sample_row(i, i % 3, seed=i), fmt) for i in range(n)]


def _gen(model, tok, prompts, speed, **kw):
    return generate(
        model,
        tok,
        prompts,
        max_new_tokens=kw.pop("max_new_tokens", 40),
        batch_size=3,
        probe_ids=[5, 6, 7],
        constraint=kw.pop("constraint", AnswerGrammar(tok, "sam")),
        speedups=speed,
        **kw,
    )


def _same(a, b) -> None:
    assert [g.token_ids for g in a] == [g.token_ids for g in b]
    assert [g.text for g in a] == [g.text for g in b]
    for x, y in zip(a, b, strict=True):
        assert x.probe_logits.shape == (len(x.token_ids), 3)
        assert np.allclose(x.probe_logits, y.probe_logits, atol=1e-4)


@pytest.mark.parametrize("do_sample", [False, True])
def test_right_drafts_are_kept_and_give_the_plain_answers(tiny, do_sample):
    """A second pass over the same prompts finds its own answers in the table: most draft tokens are kept,
    and the answers (greedy, or sampled per row and step) are the plain decoder's."""
    prompts = _prompts(5)
    kw = {"do_sample": do_sample, "seed": 3}
    plain = _gen(tiny.model, tiny.tokenizer, prompts, PLAIN, **kw)
    drafts = NgramDrafts()
    speed = dataclasses.replace(PLAIN, drafts=True)
    _same(_gen(tiny.model, tiny.tokenizer, prompts, speed, drafts=drafts, **kw), plain)
    before = drafts.accepted
    _same(_gen(tiny.model, tiny.tokenizer, prompts, Speedups(), drafts=drafts, **kw), plain)
    assert drafts.accepted - before > 0.5 * sum(len(g.token_ids) for g in plain) - 5 * 8


def test_wrong_drafts_are_rejected_without_changing_the_answers(tiny):
    """A table filled with sequences that disagree with the model: drafts are proposed and mostly rejected,
    their cache positions masked out, and the answers stay the plain decoder's."""
    prompts = _prompts(4)
    plain = _gen(tiny.model, tiny.tokenizer, prompts, PLAIN)
    drafts = NgramDrafts(orders=(1,), max_draft=6, min_share=0.0)
    vocab = len(tiny.tokenizer)
    for _ in range(3):  # every token followed by an arbitrary other one, three times over
        drafts.update(drafts.track([t for a in range(vocab) for t in (a, (7 * a + 3) % vocab)]))
    _same(_gen(tiny.model, tiny.tokenizer, prompts, Speedups(), drafts=drafts), plain)
    assert drafts.proposed - drafts.accepted >= 20  # rejected draft tokens


@pytest.fixture(scope="module")
def gqa():
    """The tiny Llama with 2 key/value heads for its 4 query heads (grouped-query attention)."""
    from samllm.models.tiny import build_model

    model = build_model(load_base(ModelConfig(TINY_MODEL, dtype="float32")).tokenizer, seed=1, kv_heads=2)
    return model.eval()


def test_packed_gqa_attention_is_transformers_sdpa(gqa):
    """The attention function alone, on a masked multi-token pass over a longer cache."""
    from transformers.integrations.sdpa_attention import sdpa_attention_forward

    from samllm.models.attention import packed_gqa_sdpa

    module = gqa.model.layers[0].self_attn
    g = torch.Generator().manual_seed(0)
    q = torch.randn(3, 4, 5, 32, generator=g)
    k, v = torch.randn(3, 2, 40, 32, generator=g), torch.randn(3, 2, 40, 32, generator=g)
    mask = torch.rand(3, 1, 5, 40, generator=g) > 0.3
    mask[..., -1] = True  # every query sees something
    ref, _ = sdpa_attention_forward(module, q, k, v, mask, scaling=0.2)
    out, _ = packed_gqa_sdpa(module, q, k, v, mask, scaling=0.2)
    assert out.shape == (3, 5, 4, 32)
    assert torch.allclose(out, ref, atol=1e-6)
    one, _ = packed_gqa_sdpa(module, q[:, :, :1], k, v, mask[:, :, :1], scaling=0.2)  # one token: as is
    assert torch.equal(one, sdpa_attention_forward(module, q[:, :, :1], k, v, mask[:, :, :1], scaling=0.2)[0])


def test_packed_gqa_gives_the_plain_answers_and_is_switched_back(gqa, tiny):
    from samllm.models.attention import NAME

    prompts = _prompts(5)
    plain = _gen(gqa, tiny.tokenizer, prompts, PLAIN)
    assert gqa.config._attn_implementation == "sdpa"
    _same(_gen(gqa, tiny.tokenizer, prompts, dataclasses.replace(PLAIN, packed_gqa=True)), plain)
    assert gqa.config._attn_implementation == NAME
    _same(_gen(gqa, tiny.tokenizer, prompts, Speedups()), plain)
    _gen(gqa, tiny.tokenizer, prompts[:1], PLAIN)
    assert gqa.config._attn_implementation == "sdpa"
