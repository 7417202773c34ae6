"""Prompts and answers: rule-based chain of thought, the three answer formats as chat messages, the
strict parser and output-size figures. Grammar: schemas/answer_grammar.md."""

from samllm.prompts.cot import notable_features, potential_behavior, thought_lines
from samllm.prompts.parse import ParsedAnswer, answer_times, parse_answer, trajectory_at
from samllm.prompts.render import (
    FORMAT_VERSIONS,
    FORMATS,
    INTENTION_LABELS,
    N_POINTS,
    PROMPT_STYLES,
    answer_text,
    build_messages,
    build_prompt_messages,
    system_text,
    user_text,
)
from samllm.prompts.sizes import count_tokens, output_size, size_report

__all__ = [
    "FORMATS",
    "FORMAT_VERSIONS",
    "INTENTION_LABELS",
    "N_POINTS",
    "PROMPT_STYLES",
    "ParsedAnswer",
    "answer_text",
    "answer_times",
    "build_messages",
    "build_prompt_messages",
    "count_tokens",
    "notable_features",
    "output_size",
    "parse_answer",
    "potential_behavior",
    "size_report",
    "system_text",
    "thought_lines",
    "trajectory_at",
    "user_text",
]
