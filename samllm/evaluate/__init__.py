"""Evaluation the way the paper does: intention accuracy per class, lateral/longitudinal RMSE per class and
per time point, time per sample, output size; Markdown/JSON tables, plots and quality gates."""

from samllm.evaluate.gates import check_gates, parse_gates
from samllm.evaluate.metrics import EvalSet, evaluate
from samllm.evaluate.report import markdown_report

__all__ = ["EvalSet", "check_gates", "evaluate", "markdown_report", "parse_gates"]
