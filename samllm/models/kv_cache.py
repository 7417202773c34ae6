"""Key/value caches of the decoder: the shared-prefix cache (`PrefixCache`: the system message's key/values,
computed once per model) and the batch's buffer cache (`BufferLayer`: one buffer per layer written in place,
instead of a cache concatenated at every step)."""

from __future__ import annotations

import functools

from samllm.models.chat import render_prompt


class PrefixCache:
    """Key/values of shared prompt prefixes, computed once and reused by every batch (and every call).

    The prefix of a system message is the token run its rendered prompts share whatever the user says (found
    by rendering two different user messages), so it never assumes how the template or the tokenizer splits
    text; a prompt that does not start with it, or has nothing after it, is prefilled whole. Key/values are
    kept per model object (its weights, dtype and device): a different model clears the cache.
    """

    def __init__(self) -> None:
        self._ids: dict[str, tuple[int, ...]] = {}
        self._kv: dict[tuple[int, ...], list] = {}
        self._model_ref = None
        self.computed = 0  # prefixes run through the model (for tests and logs)

    def prefix_ids(self, tokenizer, system: str) -> tuple[int, ...]:
        """Token ids every prompt with this system message starts with."""
        if system not in self._ids:
            a, b = (
                tokenizer(
                    render_prompt(
                        tokenizer, [{"role": "system", "content": system}, {"role": "user", "content": u}]
                    ),
                    add_special_tokens=False,
                ).input_ids
                for u in ("a", "b")
            )
            n = 0
            while n < min(len(a), len(b)) and a[n] == b[n]:
                n += 1
            self._ids[system] = tuple(a[:n])
        return self._ids[system]

    def kv(self, model, ids: tuple[int, ...]) -> list:
        """[(keys, values)] per layer, batch 1, of the prefix `ids` run through `model`."""
        import torch

        if self._model_ref is not model:
            self._kv.clear()
            self._model_ref = model
        if ids not in self._kv:
            from transformers import DynamicCache

            cache = DynamicCache(config=model.config)
            with torch.inference_mode():
                model(
                    input_ids=torch.tensor([list(ids)], device=device_of(model)),
                    use_cache=True,
                    logits_to_keep=1,
                    **{cache_kwarg(model): cache},
                )
            self._kv[ids] = [(layer.keys, layer.values) for layer in cache.layers]  # type: ignore[union-attr]
            self.computed += 1
        return self._kv[ids]


def device_of(model):
    return next(model.parameters()).device


def cache_kwarg(model) -> str:
    """The forward argument taking the KV cache: `cache` in transformers >= 5.2x, `past_key_values` before."""
    import inspect

    base = (
        model.get_base_model() if hasattr(model, "get_base_model") else model
    )  # a peft wrapper passes it on
    return "cache" if "cache" in inspect.signature(base.forward).parameters else "past_key_values"


@functools.cache
def buffer_layer_class():
    """BufferLayer, defined once on first use (transformers is imported lazily)."""
    from transformers.cache_utils import DynamicLayer

    class BufferLayer(DynamicLayer):
        """A DynamicLayer whose keys/values live in one buffer of `capacity` positions, written in place;
        the attention gets views of its filled part (the same values and shapes as DynamicLayer's
        concatenation)."""

        def __init__(self, capacity: int):
            super().__init__()
            self.capacity = capacity
            self.filled = 0

        def update(self, key_states, value_states, *args, **kwargs):
            import torch

            if not self.is_initialized:
                self.lazy_initialization(key_states, value_states)
                b, h, _, d = key_states.shape
                shape = (b, h, max(self.capacity, key_states.shape[-2]), d)
                self._k = torch.empty(shape, dtype=key_states.dtype, device=key_states.device)
                self._v = torch.empty(shape, dtype=value_states.dtype, device=value_states.device)
            n, t = self.filled, key_states.shape[-2]
            if n + t > self._k.shape[-2]:  # past the planned capacity: grow (not expected; kept correct)
                grow = max(n + t, 2 * self._k.shape[-2]) - self._k.shape[-2]
                pad = (*self._k.shape[:2], grow, self._k.shape[-1])
                self._k = torch.cat([self._k, self._k.new_empty(pad)], dim=-2)
                self._v = torch.cat([self._v, self._v.new_empty(pad)], dim=-2)
            self._k[:, :, n : n + t] = key_states
            self._v[:, :, n : n + t] = value_states
            self.filled = n + t
            self.keys, self.values = self._k[:, :, : n + t], self._v[:, :, : n + t]
            return self.keys, self.values

    return BufferLayer


def new_cache(model, capacity: int | None, prefix_kv, n_rows: int):
    """A DynamicCache for a batch of `n_rows`, started from `prefix_kv` (batch-1 per-layer key/values) if any;
    with `capacity`, its layers are BufferLayers of that many positions."""
    from transformers import DynamicCache

    if capacity is None:
        if prefix_kv is None:
            return DynamicCache(config=model.config)
        data = [(k.expand(n_rows, -1, -1, -1), v.expand(n_rows, -1, -1, -1)) for k, v in prefix_kv]
        return DynamicCache(ddp_cache_data=data, config=model.config)
    from transformers.cache_utils import DynamicLayer

    cache = DynamicCache(config=model.config)
    layer_cls = buffer_layer_class()
    if any(type(layer) is not DynamicLayer for layer in cache.layers):
        return new_cache(model, None, prefix_kv, n_rows)  # sliding-window layers and the like: as they are
    layers = [layer_cls(capacity) for _ in cache.layers]
    for layer, (k, v) in zip(layers, prefix_kv or [], strict=False):
        layer.update(k.expand(n_rows, -1, -1, -1), v.expand(n_rows, -1, -1, -1))
    cache.layers = layers
    return cache
