"""Answer formats as data: a new format is one registration; datasets, prompts, parsing, the decoding
grammar, fine-tuning config and the CLI pick it up."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from samllm.cli.main import main
from samllm.errors import SamllmError
from samllm.prompts import parse_answer, trajectory_at
from samllm.prompts.formats import AnswerFormat, format_names, get_format, register_format, unregister_format
from samllm.prompts.render import system_text


@pytest.fixture()
def sam20():
    register_format(
        AnswerFormat(
            "sam20", 1, 20, sam=True, max_new_tokens=512, description="SAM parameters, or 20 keep-lane points"
        )
    )
    yield get_format("sam20")
    unregister_format("sam20")


def test_a_registered_format_is_written_parsed_and_decoded(sam20, synthetic_prefix, tmp_path):
    out = tmp_path / "ds"
    with pytest.raises(SystemExit) as exc:
        main(["dataset", str(synthetic_prefix), str(out)])
    assert exc.value.code == 0
    rows = pq.read_table(out / "samples.parquet").to_pylist()
    assert all("answer_sam20" in r for r in rows)
    line = json.loads((out / "jsonl" / "sam20" / "train.jsonl").read_text().splitlines()[0])
    assert line["format"] == "sam20"
    system = line["messages"][0]["content"]
    assert system == system_text("sam20") and "20 points, one every 0.2 s" in system and "- SAM:" in system
    keep = [r for r in rows if r["intention"] == 0][:5]
    lc = [r for r in rows if r["intention"] != 0][:5]
    assert keep and lc
    times = np.round(np.arange(1, 21) * 0.2, 9)
    for r in keep:
        parsed = parse_answer(r["answer_sam20"], "sam20")
        assert parsed.ok and parsed.points.shape == (20, 2), parsed.reason
        truth = np.column_stack(
            [np.interp(times, r["gt_t"], r["gt_x"]), np.interp(times, r["gt_t"], r["gt_y"])]
        )
        np.testing.assert_allclose(trajectory_at(parsed, times, r["vx"]), truth, atol=0.006)
    for r in lc:
        parsed = parse_answer(r["answer_sam20"], "sam20")
        assert (
            parsed.ok
            and parsed.sam_params is not None
            and parsed.sam_params["W"] == pytest.approx(r["sam_W"], abs=0.006)
        )


def test_the_other_layers_accept_it(sam20):
    import importlib

    from samllm.finetune.adapter import format_version
    from samllm.finetune.config import FinetuneConfig, default_max_new_tokens
    from samllm.models import TINY_MODEL, ModelConfig, load_base
    from samllm.models.grammar import AnswerGrammar

    assert "sam20" in format_names() and format_version("sam20") == "1"
    assert default_max_new_tokens("sam20") == 512
    FinetuneConfig(format="sam20")  # validated against the registry
    grammar = AnswerGrammar(load_base(ModelConfig(TINY_MODEL, dtype="float32")).tokenizer, "sam20")
    assert grammar.k == 20
    import samllm.cli.finetune_cmd as finetune_cmd

    importlib.reload(finetune_cmd)
    opt = next(p for p in finetune_cmd.finetune.params if p.name == "fmt")
    assert "sam20" in opt.type.choices


def test_formats_are_validated_and_unknown_ones_named():
    with pytest.raises(SamllmError, match="n_points must be one of"):
        AnswerFormat("lc8", 1, 8, sam=False)
    with pytest.raises(SamllmError, match="cv_offset and ca_offset exclude each other"):
        AnswerFormat("both", 1, 4, sam=True, cv_offset=True, ca_offset=True)
    with pytest.raises(SamllmError, match="registered already"):
        register_format(AnswerFormat("sam", 1, 4, sam=True))
    known = "sam, lc4, lc20, sam_cv, sam_ca"
    with pytest.raises(SamllmError, match=f"unknown answer format 'nope'; formats are {known}"):
        get_format("nope")
    assert not parse_answer("x", "nope").ok
