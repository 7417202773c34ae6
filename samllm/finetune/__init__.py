"""LoRA fine-tuning of a causal LM on the dataset's chat texts, and checked loading of the result.

`finetune(dataset, outdir, FinetuneConfig(...))` trains; `load_adapter(folder)` loads an adapter onto
its base model after checking the base-model hash and answer format.
"""

from samllm.finetune.adapter import load_adapter, read_meta
from samllm.finetune.config import FinetuneConfig
from samllm.finetune.train import find_dataset, finetune
from samllm.prompts.render import FORMATS

__all__ = ["FORMATS", "FinetuneConfig", "find_dataset", "finetune", "load_adapter", "read_meta"]
