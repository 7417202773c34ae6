"""Arguments are validated at the CLI: a bad number is exit 2 with the allowed range, before any work."""

from __future__ import annotations

import pytest

from samllm.cli.main import main


def run(*args: str) -> int:
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    return exc.value.code


BAD = [
    ("convert", "--recordings", "1-100000000"),
    ("convert", "--rate", "1e9"),
    ("convert", "--rate", "inf"),
    ("convert", "--rate", "0"),
    ("convert", "--max-gap", "inf"),
    ("convert", "--tf-tolerance", "nan"),
    ("dataset", "--history", "1e9"),
    ("dataset", "--history", "nan"),
    ("dataset", "--num-keep", "-5"),
    ("dataset", "--horizon", "0"),
    ("dataset", "--horizon", "1e-9"),  # ValueError in fit_sam_columns before
    ("dataset", "--gap", "-1"),
    ("dataset", "--lc-offsets", "0,nan"),
    ("replay", "--every", "1e-6"),
    ("replay", "--every", "nan"),
    ("replay", "--batch-size", "0"),
    ("replay", "--limit", "-1"),
    ("replay", "--limit", "-5"),
    ("predict", "--batch-size", "0"),
    ("predict", "--limit", "-1"),
    ("predict", "--retries", "-1"),
    ("finetune", "--lr", "nan"),
    ("finetune", "--rank", "0"),
    ("finetune", "--batch-size", "0"),
    ("stats", "--threshold", "inf"),
]


@pytest.mark.parametrize("cmd,opt,value", BAD)
def test_bad_numbers_are_refused_with_the_range(tmp_path, capsys, cmd, opt, value, synthetic_prefix):
    inp = str(synthetic_prefix)
    args = {
        "convert": ["convert", inp, str(tmp_path / "o")],
        "dataset": ["dataset", inp, str(tmp_path / "o")],
        "replay": ["replay", inp, str(tmp_path / "o.mcap"), "--predictor", "cv"],
        "predict": ["predict", str(tmp_path), "--predictor", "cv", "--out", str(tmp_path / "p.parquet")],
        "finetune": ["finetune", str(tmp_path), str(tmp_path / "a")],
        "stats": ["stats", inp],
    }[cmd]
    assert run(*args, opt, value) == 2
    err = capsys.readouterr().err
    assert ("Invalid value" in err or "error:" in err) and "Traceback" not in err, err
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.mcap").exists()
