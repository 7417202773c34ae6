"""Exact decoding optimisations (issue 15): shared-prefix KV cache, grammar fast-forward and length-sorted
batches give the same answers as the plain decoder; sorting restores the input order; prefixes that do not
fit a prompt fall back to a whole prefill. Timing is measured in bench/llm.py, never here."""

from __future__ import annotations

import dataclasses
import zlib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("transformers")

from llm_fixtures import sample_row  # noqa: E402

from samllm.models import TINY_MODEL, ModelConfig, load_base  # noqa: E402
from samllm.models.generate import PLAIN, PrefixCache, Speedups, generate  # noqa: E402
from samllm.models.grammar import AnswerGrammar  # noqa: E402
from samllm.prompts import answer_text, build_prompt_messages  # noqa: E402
from samllm.prompts.render import FORMATS, SAM_FORMATS  # noqa: E402

VARIANTS = {
    "prefix": dataclasses.replace(PLAIN, prefix_cache=True),
    "fast_forward": dataclasses.replace(PLAIN, fast_forward=True),
    "sort": dataclasses.replace(PLAIN, sort_by_length=True),
    "buffer_cache": dataclasses.replace(PLAIN, buffer_cache=True),
    "drafts": dataclasses.replace(PLAIN, drafts=True),
    "drop_finished": dataclasses.replace(PLAIN, buffer_cache=True, drop_finished=True),
    "all": Speedups(),
}


@pytest.fixture(scope="module")
def tiny():
    m = load_base(ModelConfig(TINY_MODEL, dtype="float32"))
    m.tokenizer.padding_side = "left"
    return m


def mixed_rows(n: int) -> list[dict]:
    """Sample rows whose prompts differ in length (neighbours present or not, longer histories)."""
    rows = []
    for i in range(n):
        r = sample_row(i, i % 3, seed=i)
        if i % 2:
            r["lf_vx"], r["lf_dx"], r["lf_class"] = 31.0 + i, 25.0 + 3 * i, "truck"
            r["ah_vx"], r["ah_dx"], r["ah_class"] = 29.0, 40.0 + i, "car"
        if i % 3 == 1:
            k = 4 + i
            r["hist_t"] = list(np.round(np.arange(-k, 1) * 0.4, 9))
            r["hist_x"] = [r["vx"] * t for t in r["hist_t"]]
            r["hist_y"] = [0.0] * len(r["hist_t"])
        rows.append(r)
    return rows


class Scripted:
    """A constraint that forces, bans and ends rows at text-dependent places (runs of 1-5 forced tokens,
    forced EOS at different steps), so fast-forward chunks of different widths meet in one batch: the random
    tiny model follows no grammar, so AnswerGrammar alone would force only the first line."""

    def __init__(self, tokenizer):
        import torch

        self.eos = tokenizer.eos_token_id
        self.pieces = tokenizer.batch_decode([[i] for i in range(len(tokenizer))], skip_special_tokens=True)
        self.ban = torch.tensor([5, 6, 7, 40, 41])

    def action(self, text: str):
        h = zlib.crc32(text.encode())
        if len(text) > 25 and h % 13 == 0:
            return "force", self.eos
        if h % 3 == 0:
            return "force", 60 + h % 200
        if h % 5 == 0:
            return "ban", self.ban
        return "free", None


def _run(tiny, prompts, speed, constraint, **kw):
    return generate(
        tiny.model,
        tiny.tokenizer,
        prompts,
        max_new_tokens=kw.pop("max_new_tokens", 30),
        batch_size=3,
        probe_ids=[5, 6, 7],
        constraint=constraint,
        speedups=speed,
        **kw,
    )


def _same(a, b) -> None:
    assert [g.text for g in a] == [g.text for g in b]
    assert [g.token_ids for g in a] == [g.token_ids for g in b]
    for x, y in zip(a, b, strict=True):
        assert x.probe_logits.shape == (len(x.token_ids), 3)
        assert np.allclose(x.probe_logits, y.probe_logits, atol=1e-4)
        assert x.prompt_tokens == y.prompt_tokens


@pytest.mark.parametrize(
    ("fmt", "constraint"), [("sam", "grammar"), ("sam_cv", "grammar"), ("sam_cv", "scripted")]
)
@pytest.mark.slow  # > 5 s (the durations list of a full run)
def test_optimised_greedy_answers_are_byte_identical_to_plain(tiny, fmt, constraint):
    """7 prompts of mixed lengths in batches of 3 (a partial last batch): each optimisation alone and all
    together give the plain decoder's text, tokens and probe logits, in the input order."""
    prompts = [build_prompt_messages(r, fmt) for r in mixed_rows(7)]
    assert len({len(p[1]["content"]) for p in prompts}) >= 4
    con = AnswerGrammar(tiny.tokenizer, fmt) if constraint == "grammar" else Scripted(tiny.tokenizer)
    plain = _run(tiny, prompts, PLAIN, con)
    for speed in VARIANTS.values():
        _same(_run(tiny, prompts, speed, con), plain)


@pytest.mark.parametrize("fmt", SAM_FORMATS)
def test_sampled_retries_do_not_depend_on_the_optimisations(tiny, fmt):
    """Seeded sampling draws per row and step, so retries are the same with every optimisation and with
    the row alone; another seed draws differently."""
    prompts = [build_prompt_messages(r, fmt) for r in mixed_rows(5)]
    con = Scripted(tiny.tokenizer)
    plain = _run(tiny, prompts, PLAIN, con, do_sample=True, seed=7)
    assert len({len(g.token_ids) for g in plain}) >= 3  # rows end at different steps (forced EOS, budget)
    for speed in VARIANTS.values():
        _same(_run(tiny, prompts, speed, con, do_sample=True, seed=7), plain)
    alone = _run(tiny, prompts[2:3], Speedups(), con, do_sample=True, seed=7)
    assert alone[0].token_ids == plain[2].token_ids
    other = _run(tiny, prompts, PLAIN, con, do_sample=True, seed=8)
    assert [g.token_ids for g in other] != [g.token_ids for g in plain]


def test_plain_decoder_matches_transformers_generate(tiny, monkeypatch):
    """The plain loop is the decoder samllm used before (transformers' generate with the same constraint)."""
    prompts = [build_prompt_messages(r, "sam") for r in mixed_rows(5)]
    con = AnswerGrammar(tiny.tokenizer, "sam")
    ours = _run(tiny, prompts, PLAIN, con)
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[2] / "bench"))
    from hf_reference import generate_hf  # the reference decoder is not part of samllm

    ref = generate_hf(
        tiny.model,
        tiny.tokenizer,
        prompts,
        max_new_tokens=30,
        batch_size=3,
        probe_ids=[5, 6, 7],
        constraint=con,
    )
    _same(ours, ref)


def test_prefix_cache_is_computed_once_and_reused_across_calls(tiny):
    prompts = [build_prompt_messages(r, "sam_cv") for r in mixed_rows(4)]
    cache = PrefixCache()
    first = _run(tiny, prompts, Speedups(), None, prefix_cache=cache)
    again = _run(tiny, prompts[::-1], Speedups(), None, prefix_cache=cache)
    assert cache.computed == 1
    ids = cache.prefix_ids(tiny.tokenizer, prompts[0][0]["content"])
    assert len(ids) > 50  # the whole system message
    _same(again[::-1], first)
    other = [build_prompt_messages(r, "sam") for r in mixed_rows(2)]  # another format: another prefix
    _run(tiny, other + prompts[:1], Speedups(), None, prefix_cache=cache)
    assert cache.computed == 2


def test_prompts_that_do_not_fit_the_shared_prefix_are_still_right(tiny, monkeypatch):
    """No system message, an empty user message, and prefixes longer than or equal to a whole prompt (they
    fall back to a whole prefill), mixed in one call with prompts that use the prefix."""
    rows = mixed_rows(4)
    sam = [build_prompt_messages(r, "sam") for r in rows]
    odd = [
        [{"role": "user", "content": "vx = 110 km/h"}],
        [{"role": "system", "content": sam[0][0]["content"]}, {"role": "user", "content": ""}],
        [{"role": "system", "content": "Short."}, {"role": "user", "content": "x"}],
    ]
    prompts = [sam[0], odd[0], sam[1], odd[1], odd[2], sam[2], sam[3]]
    plain = _run(tiny, prompts, PLAIN, Scripted(tiny.tokenizer))
    _same(_run(tiny, prompts, Speedups(), Scripted(tiny.tokenizer)), plain)

    # a "prefix" that is a whole prompt plus more, or exactly a whole prompt: neither may be used for it
    from samllm.models.generate import render_prompt

    whole = tuple(tiny.tokenizer(render_prompt(tiny.tokenizer, odd[2]), add_special_tokens=False).input_ids)
    for fake in (whole + (5, 6), whole, whole[:3]):
        cache = PrefixCache()
        monkeypatch.setattr(cache, "prefix_ids", lambda tok, system, f=fake: f)
        _same(_run(tiny, prompts, Speedups(), Scripted(tiny.tokenizer), prefix_cache=cache), plain)
        assert cache.computed == (1 if fake == whole[:3] else 0)


@pytest.mark.parametrize("fmt", FORMATS)
def test_grammar_forces_only_the_canonical_tokens_of_real_answers(tiny, fmt):
    """Walking the tokens of reference answers through AnswerGrammar: every forced token is the one the
    answer's own tokenization has there, nothing it holds is banned, and a good share of it is forced."""
    g = AnswerGrammar(tiny.tokenizer, fmt)
    tok = tiny.tokenizer
    forced = total = 0
    for r in mixed_rows(6):
        ids = tok(answer_text(r, fmt), add_special_tokens=False).input_ids + [tok.eos_token_id]
        text = ""
        for t in ids:
            kind, arg = g.action(text)
            if kind == "force":
                assert arg == t, (text[-40:], g.pieces[arg], g.pieces[t])
                forced += 1
            elif kind == "ban":
                assert not bool((arg == t).any()), text[-40:]
            text += g.pieces[t]
            total += 1
    assert forced / total > 0.2


def test_grammar_leaves_the_model_free_once_the_text_leaves_the_grammar(tiny):
    g = AnswerGrammar(tiny.tokenizer, "sam")
    assert g.expected("") == ("Thought:\n- Notable features: ", "line")
    assert g.expected("Thought:\n- Notable features: a b") is None  # the model's words
    assert g.expected("Thoughts") is None and g.action("Thoughts") == ("free", None)
    done = 'Thought:\n- Notable features: a\n- Potential behavior: b\nFinal Answer:\n- Intention: "1'
    assert g.expected(done) == (': Left lane change"\n- SAM: "W=', "number")
    assert g.expected(done + ': Left lane change"\n- SAM: "W=1.2') is None  # inside a number
    assert g.expected(done + ': Left lane change"\n- SAM: "W=1.25') == (", D=", "number")
    end = done + ': Left lane change"\n- SAM: "W=1.25, D=2.00, v0=0.10, dvx=-0.30"'
    assert g.expected(end) == ("", "eos") and g.action(end) == ("force", tiny.tokenizer.eos_token_id)


def test_predictor_sorts_a_run_and_restores_its_order(tiny):
    """LLMPredictor.batch_order sorts by prompt tokens; predictions come back in the input order and are
    the same with and without sorting and the other optimisations."""
    from samllm.predictors.llm import LLMPredictor

    rows = mixed_rows(6)
    common = dict(
        adapter="none",
        model=TINY_MODEL,
        format="sam",
        dtype="float32",
        retries=1,
        max_new_tokens=24,
        batch_size=2,
    )
    fast = LLMPredictor(**common)
    plain = LLMPredictor(
        **common,
        prefix_cache=False,
        fast_forward=False,
        sort_by_length=False,
    )
    order = fast.batch_order(rows)
    assert sorted(order) == list(range(6)) and order != list(range(6))
    lengths = [
        fast.loaded.tokenizer(
            fast.loaded.tokenizer.apply_chat_template(
                build_prompt_messages(rows[i], "sam"), add_generation_prompt=True, tokenize=False
            )
        ).input_ids
        for i in order
    ]
    assert [len(x) for x in lengths] == sorted(len(x) for x in lengths)
    assert plain.batch_order(rows) is None
    a, b = fast.predict(rows), plain.predict(rows)
    assert [p.sample_id for p in a] == [r["sample_id"] for r in rows]
    assert [p.raw_text for p in a] == [p.raw_text for p in b]
    assert [p.attempts for p in a] == [p.attempts for p in b]
    cfg = fast.describe()["config"]
    assert cfg["prefix_cache"] and cfg["fast_forward"] and cfg["sort_by_length"] and cfg["quantize"] is None


def test_int8_quantisation_runs_on_cpu_and_is_refused_elsewhere():
    import torch

    from samllm.errors import SamllmError
    from samllm.predictors.llm import LLMPredictor

    q = LLMPredictor(
        adapter="none", model=TINY_MODEL, format="sam", retries=0, max_new_tokens=8, quantize="int8"
    )
    assert q.describe()["config"]["quantize"] == "int8" and q.loaded.dtype == "float32"
    q_proj = q.loaded.model.model.layers[0].self_attn.q_proj
    assert "quantized.dynamic" in type(q_proj).__module__
    assert q_proj.weight().qscheme() == torch.per_channel_affine  # one scale per output channel
    assert type(q.loaded.model.get_output_embeddings()) is torch.nn.Linear  # the head stays float32
    (pred,) = q.predict([sample_row(0, 0)])
    assert 1 <= pred.tokens <= 8
    with pytest.raises(SamllmError, match="float32"):
        LLMPredictor(adapter="none", model=TINY_MODEL, format="sam", dtype="bfloat16", quantize="int8")
    with pytest.raises(SamllmError, match="CPU"):
        LLMPredictor(adapter="none", model=TINY_MODEL, format="sam", device="cuda", quantize="int8")
    with pytest.raises(SamllmError, match="quantisation"):
        LLMPredictor(adapter="none", model=TINY_MODEL, format="sam", quantize="int4")


def test_predict_in_order_calls_in_batch_order_and_restores_the_input_order():
    from samllm.predictors.ordering import predict_in_order

    class Reversed:
        name = "reversed"

        def __init__(self):
            self.calls: list[list[int]] = []

        def batch_order(self, rows):
            return list(range(len(rows)))[::-1]

        def predict(self, rows):
            self.calls.append([r["i"] for r in rows])
            return [r["i"] for r in rows]

    rows = [{"i": i} for i in range(7)]
    p = Reversed()
    seen = []
    assert predict_in_order(p, rows, 3, lambda n, total: seen.append((n, total))) == list(range(7))
    assert p.calls == [[6, 5, 4], [3, 2, 1], [0]] and seen == [(0, 7), (3, 7), (3, 7), (1, 7)]
    p.batch_order = lambda rows: None  # no preference: input order
    p.calls = []
    assert predict_in_order(p, rows, 4) == list(range(7)) and p.calls == [[0, 1, 2, 3], [4, 5, 6]]


@pytest.mark.parametrize("command", ["predict", "replay"])
def test_cli_speed_options_reach_the_predictor(command, monkeypatch, tmp_path):
    """Both commands document the options and pass them on (defaults: the exact ones on, no quantisation)."""
    from click.testing import CliRunner

    from samllm.cli.main import cli as main

    help_text = CliRunner().invoke(main, [command, "--help"]).output
    for opt in (
        "--prefix-cache",
        "--no-fast-forward",
        "--sort-by-length",
        "--no-buffer-cache",
        "--pack-weights",
        "--quantize",
    ):
        assert opt in help_text
    if command == "predict":
        import samllm.predictors.run as run_mod

        got = {}

        def fake(dataset, predictor, out, **kw):
            got.update(kw)
            return {}

        monkeypatch.setattr(run_mod, "run_predict", fake)
        ds = tmp_path / "samples.parquet"
        ds.write_bytes(b"")
        r = CliRunner().invoke(
            main,
            [
                "predict",
                str(ds),
                "-o",
                str(tmp_path / "p.parquet"),
                "--no-prefix-cache",
                "--no-pack-weights",
                "--quantize",
                "int8",
            ],
        )
        assert r.exit_code == 0, r.output
        assert got["prefix_cache"] is False and got["fast_forward"] is True and got["sort_by_length"] is True
        assert got["buffer_cache"] is True and got["pack_weights"] is False
        assert got["quantize"] == "int8"


@pytest.fixture(scope="module")
def tiny_bf16():
    from samllm.models.capability import cpu_bf16_runs

    if not cpu_bf16_runs():
        pytest.skip("bfloat16 is declared unusable on this CPU (SAMLLM_CPU_BF16=none)")
    m = load_base(ModelConfig(TINY_MODEL, dtype="bfloat16", device="cpu"))
    m.tokenizer.padding_side = "left"
    return m


def test_packed_bfloat16_linears_give_the_same_logits_and_answers(tiny_bf16):
    """bfloat16 on the CPU: the oneDNN-prepacked Linear layers give bit-identical logits (so the same answers)
    as the plain layers, and unpacking restores the modules' own forward."""
    import torch

    from samllm.models.capability import cpu_bf16_packable
    from samllm.models.packing import set_packed

    if not cpu_bf16_packable():
        pytest.skip(NOT_PACKABLE)
    model = tiny_bf16.model
    ids = torch.tensor([[5, 17, 99, 3, 250, 41, 8]])
    with torch.inference_mode():
        set_packed(model, False)
        plain = model(input_ids=ids).logits
        n = set_packed(model, True)
        packed = model(input_ids=ids).logits
    assert n == sum(isinstance(m, torch.nn.Linear) for m in model.modules())
    assert torch.equal(plain, packed)
    assert set_packed(model, False) == 0
    assert all("forward" not in vars(m) for m in model.modules())
    prompts = [build_prompt_messages(r, "sam") for r in mixed_rows(5)]
    con = AnswerGrammar(tiny_bf16.tokenizer, "sam")
    ref = _run(tiny_bf16, prompts, PLAIN, con)
    _same(_run(tiny_bf16, prompts, dataclasses.replace(PLAIN, pack_weights=True), con), ref)
    _same(_run(tiny_bf16, prompts, dataclasses.replace(PLAIN, buffer_cache=True), con), ref)


NOT_PACKABLE = (
    "this CPU cannot run oneDNN's bfloat16 path (no AVX-512 BW/VL/DQ nor AVX-NE-CONVERT, or SAMLLM_CPU_BF16 "
    "declares so): the portable path is tested by test_a_cpu_without_onednn_bf16_packs_nothing"
)


def test_a_cpu_without_onednn_bf16_packs_nothing_and_answers_the_same(tiny_bf16, monkeypatch):
    """On an AVX2-only CPU (declared here, so that it runs on every machine) the decoder with packing asked
    for packs no layer, raises nothing and gives the plain decoder's answers."""
    from samllm.models import capability
    from samllm.models.packing import set_packed

    monkeypatch.setenv(capability.ENV, "emulated")
    model = tiny_bf16.model
    set_packed(model, False)
    assert set_packed(model, True) == 0
    set_packed(model, False)
    prompts = [build_prompt_messages(r, "sam") for r in mixed_rows(3)]
    con = AnswerGrammar(tiny_bf16.tokenizer, "sam")
    ref = _run(tiny_bf16, prompts, PLAIN, con)
    _same(_run(tiny_bf16, prompts, dataclasses.replace(PLAIN, pack_weights=True), con), ref)


def test_float32_and_training_are_never_packed(tiny):
    """float32 weights stay on MKL's kernels (oneDNN's packed float32 linear is not bit-identical)."""
    from samllm.models.packing import set_packed

    assert set_packed(tiny.model, True) == 0
    set_packed(tiny.model, False)


def test_buffer_cache_that_must_grow_still_gives_the_plain_answers(tiny, monkeypatch):
    """A planned capacity that is too small (chunks padded to the widest row) grows the buffer, same
    answers."""
    import samllm.models.batch as g

    prompts = [build_prompt_messages(r, "sam_cv") for r in mixed_rows(4)]
    con = Scripted(tiny.tokenizer)
    ref = _run(tiny, prompts, PLAIN, con)
    real = g.new_cache
    monkeypatch.setattr(g, "new_cache", lambda model, cap, kv, n: real(model, 1 if cap else None, kv, n))
    _same(_run(tiny, prompts, Speedups(), con), ref)


def test_a_packed_model_still_trains_and_follows_weight_changes(tiny_bf16):
    """Packing is for inference only: under autograd the layers run their own forward (gradients flow; seen
    when a test trained LoRA on a model that had generated), and a weight changed in place since it was
    packed (a LoRA merge) is used as it is now, not as it was packed."""
    import torch

    from samllm.models.capability import cpu_bf16_packable
    from samllm.models.packing import set_packed

    if not cpu_bf16_packable():
        pytest.skip(NOT_PACKABLE)
    model = tiny_bf16.model
    assert set_packed(model, True) > 0
    ids = torch.tensor([[5, 17, 99, 3, 250, 41, 8]])
    layer = model.model.layers[0].mlp.down_proj
    try:
        layer.weight.requires_grad_(True)
        loss = model(input_ids=ids, labels=ids).loss
        loss.backward()
        assert layer.weight.grad is not None and float(layer.weight.grad.abs().sum()) > 0
        layer.weight.grad = None
        with torch.inference_mode():
            before = model(input_ids=ids).logits
        with torch.no_grad():
            layer.weight.mul_(2)
        with torch.inference_mode():
            after = model(input_ids=ids).logits
            set_packed(model, False)
            plain = model(input_ids=ids).logits
        assert not torch.equal(before, after) and torch.equal(after, plain)
    finally:
        with torch.no_grad():
            layer.weight.div_(2)
        layer.weight.requires_grad_(False)
        set_packed(model, False)


def test_finished_rows_leave_the_batch_and_the_answers_stay_plain(tiny, monkeypatch):
    """Rows that end early (sampled answers of different lengths) are dropped from the cache and mask; the
    others go on to the plain decoder's answers, probe logits included."""
    from samllm.models import batch as gen

    prompts = [build_prompt_messages(r, "sam_cv") for r in mixed_rows(7)]
    con = Scripted(tiny.tokenizer)
    plain = _run(tiny, prompts, PLAIN, con, max_new_tokens=40, do_sample=True, seed=7)
    assert len({len(g.token_ids) for g in plain}) >= 3
    sizes = []
    compact = gen._Batch.compact

    def spy(self):
        before = len(self.slots)
        compact(self)
        if len(self.slots) < before:
            sizes.append((before, len(self.slots)))
            assert self.mask.shape[0] == len(self.slots)
            assert all(layer._k.shape[0] == len(self.slots) for layer in self.cache_arg["cache"].layers)

    monkeypatch.setattr(gen._Batch, "compact", spy)
    _same(_run(tiny, prompts, Speedups(), con, max_new_tokens=40, do_sample=True, seed=7), plain)
    assert sizes  # some batch did shrink
