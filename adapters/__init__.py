"""Package data: the shipped LoRA adapters (one self-describing folder each), found by
`samllm.predictors.llm.default_adapter`."""

#: The adapter `samllm predict --predictor llm` and `samllm replay` use when given neither --adapter nor
#: --format (chosen on held-out simulated recordings; its TRAINING.md says how).
DEFAULT = "smollm2-135m-sam_ca"
