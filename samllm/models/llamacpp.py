"""The llama.cpp backend of the decoder: the same prompts, answer grammar, probes and seeded retries as
samllm.models.generate, with the forward passes run by llama.cpp (through llama-cpp-python's low-level
bindings) on a GGUF export of the loaded model (samllm.models.gguf_export).

Only the forward pass changes. Tokenizing, the chat template, the grammar's forced and banned tokens
(samllm.models.grammar), greedy choice and the seeded top-p sampler of the retries are samllm's own, so an
answer is the same text whenever the two backends' logits pick the same tokens. What llama.cpp adds is its
CPU kernels: in float32 the same arithmetic in another order; in Q8_0, 8-bit weight blocks with 8-bit
activations in the dot products (approximate: bench/RESULTS.md measures the answers' changes).

One llama.cpp context serves a predictor: sequence 0 holds the shared system prefix, and the rows of a
batch are sequences 1..B that start from a copy of it (a unified KV cache, so the copy costs nothing),
prefilled together in one call and then decoded together, one chunk per row and step (the chosen token and
the tokens the grammar forces after it).
"""

from __future__ import annotations

import ctypes
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from samllm.errors import SamllmError


def available() -> bool:
    """Whether llama-cpp-python is installed (`pip install 'samllm[llamacpp]'`)."""
    import importlib.util

    return importlib.util.find_spec("llama_cpp") is not None


def _lib():
    """llama-cpp-python's low-level bindings; MissingExtra (naming the extra) when not installed."""
    from samllm.extras import require

    require("llamacpp")
    import llama_cpp

    return llama_cpp


_LOG_CB = None  # llama.cpp keeps the pointer: the callback must outlive every context


def _quiet(lib) -> None:
    """Send llama.cpp's own log lines nowhere (samllm reports what matters itself)."""
    global _LOG_CB
    if _LOG_CB is None:
        _LOG_CB = lib.llama_log_callback(lambda level, text, user: None)
        lib.llama_log_set(_LOG_CB, ctypes.c_void_p(0))


class LlamaCppModel:
    """A GGUF model loaded into one llama.cpp context with room for `n_seq` rows of `n_ctx_seq` tokens plus
    a shared prefix sequence.

    Args:
        path: the GGUF file.
        n_seq: rows decoded together (the predictor's batch size).
        n_ctx_seq: tokens one row may hold (prompt and answer, prefix included).
        threads: CPU threads for llama.cpp's kernels.
        n_batch: most tokens passed to one llama_decode call (larger inputs are split).
        kv_f32: keep the key/value cache in float32 (llama.cpp's default is float16), as the torch decoder
            does in float32.
    """

    def __init__(
        self, path: Path, n_seq: int, n_ctx_seq: int, threads: int, n_batch: int = 4096, kv_f32: bool = True
    ):
        lib = self.lib = _lib()
        _quiet(lib)
        lib.llama_backend_init()
        mp = lib.llama_model_default_params()
        mp.n_gpu_layers = 0
        self.model = lib.llama_model_load_from_file(str(path).encode(), mp)
        if not self.model:
            raise SamllmError(f"{path}: llama.cpp could not load this GGUF file")
        cp = lib.llama_context_default_params()
        self.n_seq = max(1, int(n_seq))
        cp.n_seq_max = self.n_seq + 1
        cp.kv_unified = True
        cp.n_ctx = (self.n_seq + 1) * int(n_ctx_seq)
        cp.n_batch = int(n_batch)
        cp.n_ubatch = min(512, int(n_batch))
        cp.n_threads = cp.n_threads_batch = max(1, int(threads))
        cp.no_perf = True
        if kv_f32:
            cp.type_k = cp.type_v = 0  # GGML_TYPE_F32
        self.ctx = lib.llama_init_from_model(self.model, cp)
        if not self.ctx:
            lib.llama_model_free(self.model)
            raise SamllmError(f"{path}: llama.cpp could not create a context ({cp.n_ctx} tokens)")
        self.mem = lib.llama_get_memory(self.ctx)
        self.n_vocab = lib.llama_vocab_n_tokens(lib.llama_model_get_vocab(self.model))
        self.n_batch = int(n_batch)
        self.batch = lib.llama_batch_init(self.n_batch, 0, 1)
        self._tok = np.ctypeslib.as_array(self.batch.token, shape=(self.n_batch,))
        self._pos = np.ctypeslib.as_array(self.batch.pos, shape=(self.n_batch,))
        self._nseq = np.ctypeslib.as_array(self.batch.n_seq_id, shape=(self.n_batch,))
        self._out = np.ctypeslib.as_array(self.batch.logits, shape=(self.n_batch,))
        self._seq = [self.batch.seq_id[i] for i in range(self.n_batch)]
        self.prefix: tuple[int, ...] | None = None  # the tokens sequence 0 holds

    def close(self) -> None:
        lib = self.lib
        if getattr(self, "batch", None) is not None:
            lib.llama_batch_free(self.batch)
            self.batch = None
        if getattr(self, "ctx", None):
            lib.llama_free(self.ctx)
            self.ctx = None
        if getattr(self, "model", None):
            lib.llama_model_free(self.model)
            self.model = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown: the library may be gone
            pass

    def decode(self, tokens: Sequence[int], pos: Sequence[int], seqs: Sequence[int], out: Sequence[bool]):
        """Run tokens (with their positions and sequences) through the model: the logits of the tokens
        flagged in `out`, (n_flagged, vocabulary) float32, in input order. Inputs longer than n_batch are
        split over several calls."""
        lib = self.lib
        n = len(tokens)
        res: list[np.ndarray] = []
        for a in range(0, n, self.n_batch):
            b = min(n, a + self.n_batch)
            k = b - a
            self._tok[:k] = tokens[a:b]
            self._pos[:k] = pos[a:b]
            self._nseq[:k] = 1
            self._out[:k] = np.asarray(out[a:b], dtype=np.int8)
            for i in range(k):
                self._seq[i][0] = seqs[a + i]
            self.batch.n_tokens = k
            rc = lib.llama_decode(self.ctx, self.batch)
            if rc != 0:
                raise SamllmError(f"llama.cpp decode failed (code {rc}; context full or out of memory)")
            n_out = int(np.count_nonzero(self._out[:k]))
            if n_out:
                ptr = lib.llama_get_logits(self.ctx)
                res.append(np.ctypeslib.as_array(ptr, shape=(n_out, self.n_vocab)).copy())
        return np.concatenate(res) if res else np.zeros((0, self.n_vocab), np.float32)

    def clear(self, seq: int) -> None:
        self.lib.llama_memory_seq_rm(self.mem, seq, -1, -1)

    def set_prefix(self, prefix: tuple[int, ...] | None) -> None:
        """Make sequence 0 hold `prefix` (computed once, kept until another prefix is asked)."""
        if prefix == self.prefix:
            return
        self.clear(0)
        self.prefix = None
        if prefix:
            n = len(prefix)
            self.decode(prefix, range(n), [0] * n, [False] * n)
        self.prefix = prefix

    def start_row(self, seq: int, plen: int) -> None:
        """Empty sequence `seq` and start it from the first `plen` positions of the prefix."""
        self.clear(seq)
        if plen:
            self.lib.llama_memory_seq_cp(self.mem, 0, seq, 0, plen)


def _choose(action, logits: np.ndarray, do_sample, temperature, top_p, key, step) -> int:
    """A row's next token given the constraint's `action` for its text, as the torch decoder chooses it
    (samllm.models.batch._Batch.choose)."""
    kind, arg = action
    if kind == "force":
        return int(arg)
    if kind == "ban":
        logits = logits.copy()
        logits[np.asarray(arg)] = -np.inf
    elif kind == "bias":
        logits = logits.copy()
        logits[np.asarray(arg[0])] += arg[1]
    if do_sample:
        import torch

        from samllm.models.sampling import sample_token

        return sample_token(torch.from_numpy(logits), temperature, top_p, key, step)
    return int(np.argmax(logits))


class _Rows:
    """The per-row state of one llama.cpp batch: tokens, probe logits, text, done, next position."""

    def __init__(self, n: int, eos: int, max_new_tokens: int, pieces: list[str], constraint, probe_ids):
        self.tokens: list[list[int]] = [[] for _ in range(n)]
        self.probes: list[list[np.ndarray]] = [[] for _ in range(n)]
        self.texts = [""] * n
        self.done = [False] * n
        self.eos, self.max_new_tokens, self.pieces, self.constraint = eos, max_new_tokens, pieces, constraint
        self.probe = np.asarray(probe_ids, dtype=np.int64)

    def add(self, j: int, t: int) -> None:
        self.tokens[j].append(t)
        self.texts[j] += self.pieces[t]
        self.done[j] = t == self.eos or len(self.tokens[j]) >= self.max_new_tokens

    def action(self, text: str):
        return self.constraint.action(text) if self.constraint is not None else ("free", None)

    def draft(self, j: int, drafts) -> tuple[list[int], list]:
        """Row j's draft tokens that the constraint allows, each with the constraint's action before it."""
        from samllm.models.drafts import allowed_draft

        room = self.max_new_tokens - len(self.tokens[j])
        return allowed_draft(drafts, self.tokens[j], self.texts[j], room, self.action, self.pieces, self.eos)


def decode_batch_llamacpp(
    lm: LlamaCppModel,
    seqs: list[list[int]],
    prefix: tuple[int, ...] | None,
    *,
    eos: int,
    max_new_tokens: int,
    probe_ids: list[int],
    constraint,
    pieces: list[str],
    do_sample: bool,
    temperature: float,
    top_p: float,
    keys: list[int],
    drafts=None,
) -> list[tuple[list[int], np.ndarray]]:
    """Decode one batch of at most lm.n_seq prompts: [(token ids, probe logits)] per row (the contract of
    samllm.models.batch.decode_batch, with fast-forward of the grammar's forced tokens and, given `drafts`
    (samllm.models.drafts.NgramDrafts), speculative drafts kept as far as the model chooses them itself;
    the cache positions of rejected drafts are removed)."""
    n = len(seqs)
    if n > lm.n_seq:
        raise SamllmError(f"a batch of {n} rows for a llama.cpp context of {lm.n_seq}")
    lm.set_prefix(prefix)
    plen = len(prefix) if prefix else 0
    toks: list[int] = []
    pos: list[int] = []
    sq: list[int] = []
    out: list[bool] = []
    for r, s in enumerate(seqs):
        lm.start_row(r + 1, plen)
        tail = s[plen:]
        toks += tail
        pos += range(plen, plen + len(tail))
        sq += [r + 1] * len(tail)
        out += [False] * (len(tail) - 1) + [True]
    last = list(lm.decode(toks, pos, sq, out))
    lengths = [len(s) for s in seqs]
    st = _Rows(n, eos, max_new_tokens, pieces, constraint, probe_ids)
    probe, sample = st.probe, (do_sample, temperature, top_p)
    sids = [drafts.track(t) for t in st.tokens] if drafts is not None else []
    live = list(range(n))  # rows whose logits `last` holds, in order
    while True:
        chunks: dict[int, tuple[list[int], list[int], list]] = {}  # committed, draft, draft actions
        for j, lg in zip(live, last, strict=True):
            if st.done[j]:
                continue
            if len(probe):
                st.probes[j].append(lg[probe])
            t = _choose(st.action(st.texts[j]), lg, *sample, keys[j], len(st.tokens[j]))
            st.add(j, t)
            chunk = [t]
            while constraint is not None and not st.done[j]:
                kind, arg = st.action(st.texts[j])
                if kind != "force":
                    break
                st.add(j, int(arg))
                chunk.append(int(arg))
            draft: tuple[list[int], list] = ([], [])
            if drafts is not None and not st.done[j]:
                drafts.update(sids[j])
                draft = st.draft(j, drafts)
            chunks[j] = (chunk, *draft)
        # run the chunks while a row goes on, or to read the probe logits of tokens forced after a row's
        # last choice
        need = {j: c for j, c in chunks.items() if not st.done[j] or (len(probe) and len(c[0]) > 1)}
        if not need:
            break
        toks, pos, sq, out = [], [], [], []
        first: dict[int, int] = {}  # per row: the chunk position of its first output
        for j, (c, d, _) in need.items():
            toks += c + d
            pos += range(lengths[j], lengths[j] + len(c) + len(d))
            sq += [j + 1] * (len(c) + len(d))
            # the probes read every forced token's logits; else from the last committed token on
            first[j] = 0 if len(probe) else len(c) - 1
            out += [False] * first[j] + [True] * (len(c) + len(d) - first[j])
        logits = lm.decode(toks, pos, sq, out)
        live, last, k = [], [], 0
        for j, (c, d, acts) in need.items():
            m = len(c) + len(d) - first[j]
            block = logits[k : k + m]
            k += m
            for i in range(1, len(c)):  # probe logits of forced tokens: the output before each of them
                st.probes[j].append(block[i - 1 - first[j]][probe])
            kept = 0
            for i, t in enumerate(d):
                lg = block[len(c) - 1 + i - first[j]]
                if st.done[j] or _choose(acts[i], lg, *sample, keys[j], len(st.tokens[j])) != t:
                    break
                if len(probe):
                    st.probes[j].append(lg[probe])
                st.add(j, t)
                kept += 1
            if drafts is not None and d:
                drafts.proposed += len(d)
                drafts.accepted += kept
            lengths[j] += len(c) + kept
            if kept < len(d):  # the rejected drafts leave the cache
                lm.lib.llama_memory_seq_rm(lm.mem, j + 1, lengths[j], -1)
            if not st.done[j]:
                live.append(j)
                last.append(block[len(c) - 1 + kept - first[j]])
        if not live:
            break
    for r in range(n):
        lm.clear(r + 1)
    if drafts is not None:
        for sid in sids:
            drafts.finish(sid)
    return [
        (st.tokens[j], np.array(st.probes[j], dtype=np.float32).reshape(len(st.tokens[j]), len(probe)))
        for j in range(n)
    ]


def generate_llamacpp(
    lm: LlamaCppModel,
    tokenizer,
    prompts,
    *,
    max_new_tokens: int = 256,
    batch_size: int = 8,
    probe_ids: Sequence[int] = (),
    do_sample: bool = False,
    temperature: float = 0.7,
    top_p: float = 0.95,
    seed: int = 0,
    constraint=None,
    prefix_cache=None,
    use_prefix: bool = True,
    sort_by_length: bool = True,
    drafts=None,
):
    """`samllm.models.generate.generate` on the llama.cpp backend: the same arguments (`use_prefix` and
    `sort_by_length` as the Speedups of those names, `drafts` an NgramDrafts table or None), the same
    `Generation` results in input order."""
    from samllm.models.chat import pad_eos, render_prompt
    from samllm.models.generate import _batches, _pieces, _prefixes, generation
    from samllm.models.kv_cache import PrefixCache
    from samllm.models.sampling import row_key

    _, eos = pad_eos(tokenizer)
    encoded = [tokenizer(render_prompt(tokenizer, p), add_special_tokens=False).input_ids for p in prompts]
    cache = prefix_cache if prefix_cache is not None else PrefixCache()
    prefixes = _prefixes(tokenizer, prompts, encoded, cache) if use_prefix else [None] * len(prompts)
    pieces = _pieces(tokenizer, constraint)
    results: list = [None] * len(prompts)
    for rows in _batches(encoded, prefixes, min(batch_size, lm.n_seq), sort_by_length):
        shared = {prefixes[i] for i in rows}
        prefix = shared.pop() if len(shared) == 1 else None
        t0 = time.perf_counter()
        outs = decode_batch_llamacpp(
            lm,
            [encoded[i] for i in rows],
            prefix,
            eos=eos,
            max_new_tokens=max_new_tokens,
            probe_ids=list(probe_ids),
            constraint=constraint,
            pieces=pieces,
            do_sample=do_sample,
            temperature=temperature,
            top_p=top_p,
            keys=[row_key(seed, encoded[i]) for i in rows],
            drafts=drafts,
        )
        elapsed = time.perf_counter() - t0
        for i, (token_ids, probes) in zip(rows, outs, strict=True):
            results[i] = generation(tokenizer, token_ids, probes, elapsed, len(rows), len(encoded[i]))
    return results
