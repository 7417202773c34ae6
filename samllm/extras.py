"""The optional parts of samllm (pyproject's extras), what each needs, and how to install one.

samllm is installed from its repository (a checkout, or a wheel built from it), not from PyPI, so an
install hint names both ways rather than `pip install samllm[...]`.
"""

from __future__ import annotations

from importlib.util import find_spec

from samllm.errors import SamllmError

#: extra -> the modules it brings (import names) and what it is for.
EXTRAS: dict[str, tuple[tuple[str, ...], str]] = {
    "llm": (("torch", "transformers", "peft", "safetensors", "tokenizers", "gguf"), "the LLM predictor"),
    "sim": (("libsumo", "sumolib"), "the SUMO simulator"),
    "plot": (("matplotlib",), "plots"),
    "ray": (("ray",), "the Ray engine"),
    "llamacpp": (("llama_cpp",), "the llama.cpp backend (--backend llamacpp)"),
}


class MissingExtra(SamllmError):
    """An optional part of samllm is not installed (the message names the extra and how to add it)."""


def install_hint(extra: str) -> str:
    """How to add `extra`: from a checkout, or to an installed wheel."""
    return f"pip install -e '.[{extra}]' in a samllm checkout, or pip install 'samllm-<version>.whl[{extra}]'"


def missing(extra: str) -> list[str]:
    """The modules of `extra` that cannot be imported here (found without importing them)."""
    mods, _ = EXTRAS[extra]
    out = []
    for m in mods:
        try:
            if find_spec(m) is None:
                out.append(m)
        except (ImportError, ValueError):
            out.append(m)
    return out


def require(extra: str, what: str | None = None) -> None:
    """Raise MissingExtra when a module of `extra` is missing.

    Args:
        extra: "llm", "sim", "plot" or "ray".
        what: what needs it, for the message (default: the extra's purpose).
    """
    gone = missing(extra)
    if gone:
        raise MissingExtra(
            f"{what or EXTRAS[extra][1]} needs samllm's {extra!r} extra ({', '.join(gone)} not installed): "
            + install_hint(extra)
        )
