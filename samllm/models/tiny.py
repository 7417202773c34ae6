"""A tiny randomly initialised Llama and a byte-level BPE tokenizer built offline, for tests.

Same module names as real Llama models (q/k/v/o_proj), so the same LoRA configuration applies; about
0.5M parameters and a ~1k vocabulary, so a training step takes milliseconds. It predicts nothing useful.
"""

from __future__ import annotations

from pathlib import Path

from samllm.models.embedded import cache_root
from samllm.store.atomic import atomic_dir

TINY_VERSION = 1
CHATML_TEMPLATE = (
    "{% for message in messages %}"
    "{{ '<|im_start|>' + message['role'] + '\n' + message['content'] + '<|im_end|>' + '\n' }}"
    "{% endfor %}"
    "{% if add_generation_prompt %}{{ '<|im_start|>assistant\n' }}{% endif %}"
)
# Words the prompts and answers use, so the BPE merges make sequences short; anything else falls back
# to single bytes (byte-level BPE covers every input).
_CORPUS = """
You are an expert driving prediction model. Predict the intention and the 4-second trajectory of the
target vehicle. Coordinates: x along the direction the target faces, y to its left, origin (0,0).
The target is driving on a three-lane highway, located at the rightmost lane, middle lane, leftmost lane,
two-lane four-lane. Velocity vx vy km/h, acceleration ax ay m/s^2. Type Car Truck width length m.
Positions over the last 2 seconds: (-40.12,0.03), (-32.10,0.02), (0.00,0.00).
Surrounding vehicles: Ahead, Behind, Left front, Left, Left rear, Right front, Right, Right rear:
speed distance. Thought: Notable features: Ahead is block. Ahead is free. Left front is free.
Potential behavior: Change to the left lane for overtaking. Change right to the slow lane.
Normal Keep lane. Following and Keep lane. Irregular left lane changes.
Final Answer: Intention: 0: Keep lane 1: Left lane change 2: Right lane change
Trajectory: [(34.09,0.76), (68.08,1.40), (101.97,1.76), (135.75,1.89)]
SAM parameters: W=3.50, D=4.00, v0=0.85, dvx=-0.20
"""


def build_tokenizer(vocab_size: int = 1024):
    """A byte-level BPE tokenizer (digits split one by one, as SmolLM2's) with a ChatML template."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [pre_tokenizers.Digits(individual_digits=True), pre_tokenizers.ByteLevel(add_prefix_space=False)]
    )
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        special_tokens=["<|endoftext|>", "<|im_start|>", "<|im_end|>"],
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tok.train_from_iterator([_CORPUS] * 4, trainer=trainer)
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        bos_token="<|im_start|>",
        eos_token="<|im_end|>",
        pad_token="<|im_end|>",
        unk_token="<|endoftext|>",
    )
    fast.chat_template = CHATML_TEMPLATE
    return fast


def build_model(tokenizer, seed: int = 0, kv_heads: int = 4):
    """The tiny Llama (2 layers, hidden 128, 4 attention heads on `kv_heads` key/value heads), weights drawn
    with `seed`."""
    import torch
    from transformers import LlamaConfig, LlamaForCausalLM

    config = LlamaConfig(
        vocab_size=len(tokenizer),
        hidden_size=128,
        intermediate_size=256,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_key_value_heads=kv_heads,
        max_position_embeddings=4096,
        tie_word_embeddings=True,
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
        pad_token_id=tokenizer.pad_token_id,
    )
    torch.manual_seed(seed)
    return LlamaForCausalLM(config)


def ensure_tiny_folder(seed: int = 0) -> Path:
    """Build the tiny model once into the cache folder (deterministic for a seed) and return the folder."""
    dest = cache_root() / "models" / f"tiny-random-llama-v{TINY_VERSION}-seed{seed}"
    if (dest / "config.json").is_file() and (dest / "tokenizer.json").is_file():
        return dest
    tokenizer = build_tokenizer()
    model = build_model(tokenizer, seed)
    model.generation_config.pad_token_id = tokenizer.pad_token_id
    with atomic_dir(dest) as tmp:
        model.save_pretrained(tmp)
        tokenizer.save_pretrained(tmp)
    return dest
