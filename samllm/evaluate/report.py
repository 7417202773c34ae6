"""Markdown tables in the paper's layout, several predictors side by side."""

from __future__ import annotations

from typing import Any

from samllm.evaluate.metrics import CLASSES

LABELS = {"keep": "Keep Lane", "left": "Left LC", "right": "Right LC"}


def _f(v: float | None, digits: int = 3, scale: float = 1.0) -> str:
    return "n/a" if v is None else f"{v * scale:.{digits}f}"


def _ms(v: float | None) -> str:
    """Time per sample: a baseline's few microseconds as '<0.1', not '0.0'."""
    return "n/a" if v is None else "<0.1" if v < 0.05 else f"{v:.1f}"


def _ci(acc: float | None, ci: list[float] | None) -> str:
    return "n/a" if acc is None or ci is None else f"{100 * acc:.1f} [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def accuracy_intervals(results: list[dict[str, Any]]) -> str:
    """Intention accuracy (%) with its 95 % Wilson interval, per class and overall, with n."""
    rows = [
        "| Method | " + " | ".join(f"{LABELS[c]} (n)" for c in CLASSES) + " | Overall (n) |",
        "|---" * 5 + "|",
    ]
    for r in results:
        cells = [r["predictor"]]
        for c in CLASSES:
            k = r["classes"][c]
            cells.append(f"{_ci(k['accuracy'], k.get('accuracy_ci95'))} ({k['n']})")
        cells.append(f"{_ci(r['overall_accuracy'], r.get('overall_accuracy_ci95'))} ({r['samples']})")
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def provenance(results: list[dict[str, Any]], inputs: list[str] | None = None) -> str:
    """What the figures come from: samllm's version, the inputs, and per predictor its model, adapter
    (sha256), answer format and replay mode, as the files record them."""
    from samllm.version import __version__

    lines = [f"- samllm {__version__}"]
    if inputs:
        lines.append("- inputs: " + ", ".join(f"`{p}`" for p in inputs))
    for r in results:
        m = r.get("meta") or {}
        sha = m.get("adapter_sha256")
        parts = [
            f"model `{m['model']}`" if m.get("model") else None,
            f"adapter {str(sha)[:19]}..." if sha else None,
            f"format {m['format']}" if m.get("format") else None,
            f"mode {m['mode']}" if m.get("mode") else None,
            f"{r['samples']} samples",
        ]
        lines.append(f"- {r['predictor']}: " + ", ".join(p for p in parts if p))
    return "\n".join(lines)


def same_samples(results: list[dict[str, Any]]) -> bool:
    """Whether every predictor was scored on as many samples of each class (else counts differ per row)."""
    counts = {tuple(r["classes"][c]["n"] for c in CLASSES) for r in results}
    return len(counts) <= 1


def table1(results: list[dict[str, Any]]) -> str:
    """Table 1: accuracy (%), lateral and longitudinal RMSE (m) per class, overall accuracy, time per
    sample. The class counts go in the header when every predictor was scored on as many samples of each
    class, else in a column of their own per predictor."""
    same = same_samples(results)

    def label(c: str) -> str:
        return f"{LABELS[c]} ({results[0]['classes'][c]['n']})" if same else LABELS[c]

    head = (
        "| Method | "
        + ("" if same else "n (keep/left/right) | ")
        + " | ".join(f"{label(c)} Acc | Lat | Lon" for c in CLASSES)
        + " | Overall Acc | ms/sample | tokens/sample |"
    )
    sep = "|---" * (1 + (0 if same else 1) + 3 * len(CLASSES) + 3) + "|"
    rows = [head, sep]
    for r in results:
        cells = [r["predictor"]]
        if not same:
            cells.append("/".join(str(r["classes"][c]["n"]) for c in CLASSES))
        for c in CLASSES:
            k = r["classes"][c]
            cells += [_f(k["accuracy"], 2, 100), _f(k["lat_rmse"]), _f(k["lon_rmse"])]
        cells += [
            _f(r["overall_accuracy"], 2, 100),
            _ms(r["time_per_sample_ms"]),
            _f(r["tokens_per_sample"], 1),
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def table2(results: list[dict[str, Any]]) -> str:
    """Table 2: lateral and longitudinal RMSE (m) at each time point, per class, predictors side by side."""
    names = [r["predictor"] for r in results]
    head = "| Time | Metric | " + " | ".join(f"{LABELS[c]}: {n}" for c in CLASSES for n in names) + " |"
    sep = "|---" * (2 + len(CLASSES) * len(names)) + "|"
    rows = [head, sep]
    for k, tau in enumerate(results[0]["times_s"]):
        for metric, key in (("Lateral", "lat_rmse_at"), ("Longitudinal", "lon_rmse_at")):
            cells = [f"{tau:g}s", metric]
            cells += [_f(r["classes"][c][key][k]) for c in CLASSES for r in results]
            rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def confusion(result: dict[str, Any]) -> str:
    c = result["confusion"]
    rows = [
        "| true \\ predicted | " + " | ".join(c["cols_pred"]) + " |",
        "|---" * (1 + len(c["cols_pred"])) + "|",
    ]
    for name, counts in zip(c["rows_true"], c["counts"], strict=True):
        rows.append(f"| {name} | " + " | ".join(str(v) for v in counts) + " |")
    return "\n".join(rows)


def output_sizes(results: list[dict[str, Any]]) -> str:
    rows = [
        "| Method | tokens/sample | answer chars/sample | answer numbers/sample | parse failures |",
        "|---|---|---|---|---|",
    ]
    for r in results:
        rows.append(
            f"| {r['predictor']} | {_f(r.get('tokens_per_sample'), 1)} "
            f"| {_f(r.get('answer_chars_per_sample'), 1)} "
            f"| {_f(r.get('answer_numbers_per_sample'), 1)} | {r['parse_failures']} / {r['samples']} |"
        )
    return "\n".join(rows)


def markdown_report(
    results: list[dict[str, Any]], title: str = "samllm evaluation", inputs: list[str] | None = None
) -> str:
    """The whole report: provenance, Table 1, accuracy intervals, Table 2, output sizes and a confusion
    matrix per predictor."""
    parts = [
        f"# {title}",
        "",
        provenance(results, inputs),
        "",
        "## Table 1: intention accuracy (%) and RMSE (m) per class",
        "",
        table1(results),
        "",
        "Lat/Lon pool the errors at 1, 2, 3 and 4 s; classes are the TRUE intentions.",
        "",
        "Intention accuracy (%) with its 95 % interval (Wilson):",
        "",
        accuracy_intervals(results),
        *(
            []
            if same_samples(results)
            else ["", "**Warning: the predictors were scored on different samples; compare with care.**"]
        ),
        "",
        "## Table 2: RMSE (m) per time point",
        "",
        table2(results),
        "",
        "## Output size",
        "",
        output_sizes(results),
        "",
    ]
    for r in results:
        parts += [f"## Confusion matrix: {r['predictor']}", "", confusion(r), ""]
    return "\n".join(parts)
