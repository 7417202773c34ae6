"""The llama.cpp backend (issue 23): the GGUF export holds the model's exact weights in llama.cpp's layout,
llama.cpp's logits are the torch model's, and the backend's decoder gives the torch decoder's answers
(text, tokens, probe logits, seeded retries) on the tiny Llama; the predictor option and its errors.

Tests that run llama.cpp itself need llama-cpp-python (`pip install -e '.[llamacpp]'`, `make
test-llamacpp`); the export and the option checks run without it."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")
gguf = pytest.importorskip("gguf")

from llm_fixtures import sample_row  # noqa: E402
from test_fastgen import Scripted, _same, mixed_rows  # noqa: E402

from samllm.errors import SamllmError  # noqa: E402
from samllm.models import TINY_MODEL, ModelConfig, load_base  # noqa: E402
from samllm.models.generate import PLAIN, PrefixCache, generate  # noqa: E402
from samllm.models.gguf_export import export_gguf, permute_qk  # noqa: E402
from samllm.models.grammar import AnswerGrammar  # noqa: E402
from samllm.prompts import build_prompt_messages  # noqa: E402

needs_llamacpp = pytest.mark.skipif(
    not __import__("samllm.models.llamacpp", fromlist=["available"]).available(),
    reason="llama-cpp-python not installed (pip install -e '.[llamacpp]')",
)


@pytest.fixture(scope="module")
def tiny():
    m = load_base(ModelConfig(TINY_MODEL, dtype="float32"))
    m.tokenizer.padding_side = "left"
    return m


@pytest.fixture(scope="module")
def tiny_gguf(tiny, tmp_path_factory):
    return export_gguf(tiny.model, tiny.tokenizer, tmp_path_factory.mktemp("gguf") / "tiny.gguf", "f32")


def test_permute_qk_is_the_inverse_of_transformers_gguf_reader():
    """Rows of each head go from rotate-half order (first half, second half) to interleaved pairs, and
    transformers' GGUF loader (reverse_permute) brings them back."""
    w = np.arange(2 * 8 * 3, dtype=np.float32).reshape(16, 3)  # 2 heads of 8 rows
    p = permute_qk(w, 2)
    # head 0: rows 0..3 are the first half, 4..7 the second: interleaved 0,4,1,5,2,6,3,7
    assert [int(r[0] // 3) for r in p[:8]] == [0, 4, 1, 5, 2, 6, 3, 7]
    dim = w.shape[0] // 2 // 2
    back = p.reshape(2, dim, 2, 3).swapaxes(2, 1).reshape(w.shape)  # transformers' reverse_permute_weights
    assert np.array_equal(back, w)


def test_export_holds_every_weight_in_llamacpps_layout(tiny, tiny_gguf):
    r = gguf.GGUFReader(str(tiny_gguf))
    cfg = tiny.model.config
    names = {t.name: t for t in r.tensors}
    assert len(names) == 2 + 9 * cfg.num_hidden_layers + (0 if cfg.tie_word_embeddings else 1)
    sd = {k: v.numpy() for k, v in tiny.model.state_dict().items()}
    q = names["blk.0.attn_q.weight"].data
    assert np.array_equal(
        q, permute_qk(sd["model.layers.0.self_attn.q_proj.weight"], cfg.num_attention_heads)
    )
    k = names["blk.1.attn_k.weight"].data
    assert np.array_equal(
        k, permute_qk(sd["model.layers.1.self_attn.k_proj.weight"], cfg.num_key_value_heads)
    )
    assert np.array_equal(names["blk.0.ffn_down.weight"].data, sd["model.layers.0.mlp.down_proj.weight"])
    assert np.array_equal(names["token_embd.weight"].data, sd["model.embed_tokens.weight"])
    assert r.fields["llama.block_count"].contents() == cfg.num_hidden_layers
    assert r.fields["llama.attention.head_count_kv"].contents() == cfg.num_key_value_heads
    tokens = r.fields["tokenizer.ggml.tokens"].contents()
    assert len(tokens) == cfg.vocab_size
    vocab = tiny.tokenizer.get_vocab()
    assert all(tokens[i] == t for t, i in list(vocab.items())[:50])
    assert r.fields["tokenizer.ggml.eos_token_id"].contents() == tiny.tokenizer.eos_token_id
    assert not tiny_gguf.with_name(tiny_gguf.name + ".part").exists()


def test_q8_0_export_is_8_bit_blocks_within_their_scale(tiny, tmp_path):
    path = export_gguf(tiny.model, tiny.tokenizer, tmp_path / "q8.gguf", "q8_0")
    r = gguf.GGUFReader(str(path))
    t = next(t for t in r.tensors if t.name == "blk.0.ffn_up.weight")
    assert t.tensor_type == gguf.GGMLQuantizationType.Q8_0
    back = gguf.quants.dequantize(t.data, t.tensor_type)
    want = tiny.model.state_dict()["model.layers.0.mlp.up_proj.weight"].numpy()
    step = np.abs(want).reshape(-1, 32).max(1, keepdims=True) / 127  # one scale per block of 32
    err = np.abs(back.reshape(-1, 32) - want.reshape(-1, 32)) / step
    # half a step, plus the scale's float16 rounding over up to 127 steps (127 * 2^-11 = 0.06)
    assert err.max() <= 0.5 + 0.07
    assert err.max() > 0.3  # quantised, not stored as is
    norm = next(t for t in r.tensors if t.name == "blk.0.attn_norm.weight")
    assert norm.tensor_type == gguf.GGMLQuantizationType.F32  # norms stay float32


def test_export_refuses_what_it_cannot_write(tiny, tmp_path):
    with pytest.raises(SamllmError, match="unknown GGUF weight type 'q4'"):
        export_gguf(tiny.model, tiny.tokenizer, tmp_path / "x.gguf", "q4")

    class NotLlama:
        config = type("C", (), {"model_type": "gpt2"})()

    with pytest.raises(SamllmError, match="Llama-architecture models, not 'gpt2'"):
        export_gguf(NotLlama(), tiny.tokenizer, tmp_path / "y.gguf")
    assert not any(tmp_path.iterdir())


@needs_llamacpp
def test_llamacpp_logits_are_the_torch_models(tiny, tiny_gguf):
    import torch

    from samllm.models.llamacpp import LlamaCppModel

    lm = LlamaCppModel(tiny_gguf, n_seq=2, n_ctx_seq=512, threads=1)
    ids = tiny.tokenizer("Ahead is free. Left front is block; vx=31.20", add_special_tokens=False).input_ids
    got = lm.decode(ids, range(len(ids)), [1] * len(ids), [True] * len(ids))
    with torch.inference_mode():
        want = tiny.model(torch.tensor([ids])).logits[0].numpy()
    assert got.shape == want.shape
    assert np.abs(got - want).max() < 1e-3 * max(1.0, np.abs(want).max())
    # the same tokens as a second sequence, after a copy of a prefix from sequence 0
    lm.set_prefix(tuple(ids[:5]))
    lm.start_row(2, 5)
    rest = lm.decode(ids[5:], range(5, len(ids)), [2] * (len(ids) - 5), [True] * (len(ids) - 5))
    assert np.abs(rest - want[5:]).max() < 1e-3 * max(1.0, np.abs(want).max())
    lm.close()


def _both(tiny, tiny_gguf, prompts, constraint, drafts=None, **kw):
    from samllm.models.llamacpp import LlamaCppModel, generate_llamacpp

    common = dict(max_new_tokens=30, batch_size=3, probe_ids=[5, 6, 7], constraint=constraint, **kw)
    ref = generate(tiny.model, tiny.tokenizer, prompts, speedups=PLAIN, **common)
    lm = LlamaCppModel(tiny_gguf, n_seq=3, n_ctx_seq=1024, threads=1)
    got = generate_llamacpp(lm, tiny.tokenizer, prompts, prefix_cache=PrefixCache(), drafts=drafts, **common)
    lm.close()
    return ref, got


@needs_llamacpp
@pytest.mark.parametrize(("fmt", "constraint"), [("sam_cv", "grammar"), ("sam", "scripted")])
@pytest.mark.parametrize("with_drafts", [False, True])
def test_backend_answers_are_the_torch_decoders(tiny, tiny_gguf, fmt, constraint, with_drafts):
    """7 prompts of mixed lengths in batches of 3 (prefix shared, sorted, a partial batch), with and without
    speculative drafts: the same text, tokens and probe logits as samllm's plain torch decoder, in the input
    order."""
    from samllm.models.drafts import NgramDrafts

    prompts = [build_prompt_messages(r, fmt) for r in mixed_rows(7)]
    con = AnswerGrammar(tiny.tokenizer, fmt) if constraint == "grammar" else Scripted(tiny.tokenizer)
    drafts = NgramDrafts() if with_drafts else None
    if drafts is not None:  # a warm table, so drafts are proposed (and some rejected) from the first answer
        for g in generate(tiny.model, tiny.tokenizer, prompts, max_new_tokens=30, constraint=con):
            drafts.update(drafts.track(list(g.token_ids)))
    ref, got = _both(tiny, tiny_gguf, prompts, con, drafts=drafts)
    _same(got, ref)
    if drafts is not None:
        assert drafts.accepted > 0
        if constraint == "scripted":  # answers that differ from the table's: rejected drafts leave the cache
            assert drafts.accepted < drafts.proposed


@needs_llamacpp
def test_backend_sampled_retries_are_seeded_per_row(tiny, tiny_gguf):
    """Sampled retries draw with samllm's own seeded sampler: the same answers again, the same for a row
    alone as in its batch, others for another seed. (Byte-identity with the torch decoder holds for greedy
    answers; a sampled draw near a boundary of the cumulative distribution follows float rounding.)"""
    from samllm.models.llamacpp import LlamaCppModel, generate_llamacpp

    prompts = [build_prompt_messages(r, "sam_cv") for r in mixed_rows(4)]
    lm = LlamaCppModel(tiny_gguf, n_seq=3, n_ctx_seq=1024, threads=1)
    kw = dict(max_new_tokens=30, probe_ids=[5, 6, 7], constraint=Scripted(tiny.tokenizer), do_sample=True)
    first = generate_llamacpp(lm, tiny.tokenizer, prompts, batch_size=3, seed=7, **kw)
    assert len({len(g.token_ids) for g in first}) >= 2
    _same(generate_llamacpp(lm, tiny.tokenizer, prompts, batch_size=3, seed=7, **kw), first)
    alone = generate_llamacpp(lm, tiny.tokenizer, prompts[1:2], batch_size=1, seed=7, **kw)
    assert alone[0].token_ids == first[1].token_ids
    other = generate_llamacpp(lm, tiny.tokenizer, prompts, batch_size=3, seed=8, **kw)
    assert [g.token_ids for g in other] != [g.token_ids for g in first]
    lm.close()


@needs_llamacpp
def test_predictor_backend_gives_the_torch_predictions(tmp_path, monkeypatch):
    """LLMPredictor(backend="llamacpp") on the tiny model: the export is cached under samllm's cache
    folder, made once, and the predictions (intention, trajectory, probabilities) are the torch backend's."""
    from samllm.predictors.llm import LLMPredictor

    monkeypatch.setenv("SAMLLM_CACHE", str(tmp_path / "cache"))
    rows = [sample_row(i, i % 3, seed=i) for i in range(4)]
    kw = dict(adapter="none", model=TINY_MODEL, format="sam_cv", batch_size=2, max_new_tokens=40, retries=1)
    ref = LLMPredictor(dtype="float32", **kw).predict(rows)
    p = LLMPredictor(backend="llamacpp", **kw)
    assert p.describe()["config"]["backend"] == "llamacpp"
    assert p.gguf_path.parent == tmp_path / "cache" / "gguf"
    got = p.predict(rows)
    for a, b in zip(got, ref, strict=True):
        assert a.raw_text == b.raw_text and a.intention == b.intention and a.parse_ok == b.parse_ok
        assert np.allclose(a.traj_xy, b.traj_xy)
    mtime = p.gguf_path.stat().st_mtime_ns
    LLMPredictor(backend="llamacpp", **kw)
    assert p.gguf_path.stat().st_mtime_ns == mtime  # cached, not written again


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"backend": "onnx"}, "unknown decoder backend 'onnx'"),
        ({"backend": "llamacpp", "device": "cuda"}, "runs on the CPU only, not on device 'cuda'"),
        ({"backend": "llamacpp", "dtype": "bfloat16"}, "exports float32 weights"),
        ({"backend": "llamacpp", "quantize": "int8"}, "use --gguf-type q8_0"),
        ({"backend": "llamacpp", "gguf_type": "q2"}, "unknown GGUF weight type 'q2'"),
    ],
)
def test_backend_options_are_checked_before_anything_loads(kw, message):
    from samllm.predictors.llm import _backend_options

    with pytest.raises(SamllmError, match=message):
        _backend_options(
            kw.get("backend", "torch"),
            kw.get("gguf_type", "f32"),
            kw.get("dtype", "auto"),
            kw.get("device", "auto"),
            kw.get("quantize"),
        )


def test_missing_llama_cpp_names_the_extra(monkeypatch):
    from samllm import extras
    from samllm.predictors.llm import LLMPredictor

    real = extras.find_spec
    monkeypatch.setattr(extras, "find_spec", lambda m: None if m == "llama_cpp" else real(m))
    with pytest.raises(extras.MissingExtra, match=r"llama.cpp backend.*'llamacpp' extra.*\.\[llamacpp\]"):
        LLMPredictor(adapter="none", model=TINY_MODEL, format="sam", backend="llamacpp")


@needs_llamacpp
def test_backend_applies_the_keep_bias_as_the_torch_decoder(tiny, tiny_gguf):
    """--keep-bias through llama.cpp: the same answers as the torch decoder, and +20 / -20 do flip the first
    word of the behaviour line (the random tiny model picks no keep word on its own)."""
    from llm_fixtures import HEAD, FromHead

    prompts = [build_prompt_messages(r, "sam_ca") for r in mixed_rows(5)]
    words = {}
    for bias in (20.0, -20.0):
        con = FromHead(tiny.tokenizer, AnswerGrammar(tiny.tokenizer, "sam_ca", keep_bias=bias))
        ref, got = _both(tiny, tiny_gguf, prompts, con)
        _same(got, ref)
        words[bias] = {g.text[len(HEAD) :].split()[0] for g in got}
    assert words[20.0] <= {"Normal", "Following"}
    assert not words[-20.0] & {"Normal", "Following"}
