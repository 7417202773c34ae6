"""Prepacked bfloat16 Linear weights for oneDNN on the CPU: the same numbers, without a reorder per call.

On the CPU, torch runs a bfloat16 `nn.Linear` through oneDNN, which first reorders the weight into its
blocked layout, on every call. For the small matrices of decoding (8 rows at batch 8) that reorder costs
far more than the product itself (2-core AVX-512/AMX VM: 576x1536 at M=8, 11 ms plain vs 35 us packed).
`set_packed(model, True)` reorders each bfloat16 Linear weight once
(`torch.ops.mkldnn._reorder_linear_weight`, what torch.compile's CPU freezing pass uses) and routes the
layer's forward to oneDNN's linear on it. The
kernel is the same, so the outputs are bit-identical: `set_packed` checks this on each layer's shape before
it switches, and leaves a layer unpacked where it is not (or where the ops are missing or the weight is not
a CPU bfloat16 tensor, or where this CPU cannot run oneDNN's bf16 path at all: AVX2-only CPUs, probed once by
samllm.models.capability). A packed layer still runs its own forward under autograd (the packed op has no
backward: training a model that generated before), after its weight changed in place (a LoRA merge) and
for long inputs (prefill).
float32 is left alone: oneDNN's packed float32 linear does not give MKL's float32 results bit for bit.
"""

from __future__ import annotations

_FLAG = "_samllm_packed"


def _ops_available() -> bool:
    # probed once: the reorder raises on CPUs without AVX-512 BW/VL/DQ or AVX-NE-CONVERT (AVX2-only ones)
    from samllm.models.capability import cpu_bf16_packable

    return cpu_bf16_packable()


#: Rows (batch x tokens) up to which the packed weight is used; longer inputs (prefill) run the plain layer,
#: whose per-call reorder is small next to a big product (and which was faster there: 1.55 vs 1.80 CPU-s for
#: 8 x 330 tokens of SmolLM2-135M). Both give the same numbers.
PACKED_MAX_ROWS = 256


def _packed_forward(lin, packed, bias):
    import torch

    op = torch.ops.mkldnn._linear_pointwise
    linear = torch.nn.functional.linear
    version = lin.weight._version

    def forward(x):
        # the module's own layer where the packed copy cannot stand in: autograd (training after a
        # generate), a weight changed in place since it was packed (a LoRA merge), a long input (prefill)
        if (
            torch.is_grad_enabled()
            or lin.weight._version != version
            or x.numel() > PACKED_MAX_ROWS * x.shape[-1]
        ):
            return linear(x, lin.weight, lin.bias)
        return op(x, packed, bias, "none", [], "")

    return forward


def _pack_one(lin, checked: dict) -> bool:
    import torch

    w = lin.weight
    if w.device.type != "cpu" or w.dtype != torch.bfloat16 or w.dim() != 2:
        return False
    with torch.inference_mode():
        try:
            packed = torch.ops.mkldnn._reorder_linear_weight(w.detach(), 8)
        except RuntimeError:  # a shape or CPU oneDNN's bf16 path refuses: the layer stays as it is
            return False
        bias = lin.bias.detach() if lin.bias is not None else None
        forward = _packed_forward(lin, packed, bias)
        key = (tuple(w.shape), bias is not None)
        if key not in checked:  # bit-identical to the plain layer on a decode-sized and a prefill-sized input
            gen = torch.Generator().manual_seed(0)
            ok = True
            for rows in (8, 67, PACKED_MAX_ROWS):
                x = torch.randn(rows, w.shape[1], generator=gen).to(torch.bfloat16)
                ok = ok and torch.equal(forward(x), torch.nn.functional.linear(x, w, bias))
            checked[key] = ok
        if not checked[key]:
            return False
    lin.forward = forward  # an instance attribute: nn.Module.__call__ finds it before the class's forward
    setattr(lin, _FLAG, True)
    return True


def set_packed(model, on: bool) -> int:
    """Pack (`on`) or unpack every CPU bfloat16 `nn.Linear` of `model`; returns the number of packed layers.

    Packing is for inference only (the packed op has no backward). Calling it again with the same `on` is
    cheap; unpacking restores the modules' own forward.
    """
    import torch

    usable = on and _ops_available()
    # the same request is answered from the last call's result, unless what the CPU may run changed since
    # (SAMLLM_CPU_BF16): packing asked while bf16 was declared unusable packed nothing, and must not stick
    if getattr(model, _FLAG, None) == on and getattr(model, "_samllm_pack_usable", usable) == usable:
        return int(getattr(model, "_samllm_n_packed", 0))
    n = 0
    checked: dict = {}
    for module in model.modules():
        if not isinstance(module, torch.nn.Linear):
            continue
        if getattr(module, _FLAG, False):
            del module.forward
            delattr(module, _FLAG)
        if usable and _pack_one(module, checked):
            n += 1
    setattr(model, _FLAG, on)
    model._samllm_n_packed = n
    model._samllm_pack_usable = usable
    return n
