"""Arbitrary-resolution decoding in chunks (issue 12): any number of query points per mesh at bounded
memory.

``decode_chunked(model, code, query)`` = ``model.decode(code, query)`` evaluated on consecutive
slices of the query points, concatenated along the point axis. Per-point decoders (SIS, SIS local,
TDeform) compute each query point independently of the others, so the result equals one unchunked
call up to round-off; the peak memory is that of one chunk. The chunk length is chosen from an
estimate of the decoder's activation bytes per query point (``bytes_per_query_point``) so that a
chunk's activations stay within ``CHUNK_SHARE`` of ``memory_gib`` and within ``CHUNK_BYTES_MAX``
(larger chunks are slower, not faster: ``chunk_length``).

Query dicts are those of ``TemplateContext.query_from_sphere`` / ``query_from_faces``: per-point
tensors with the point axis first; ``tri``/``bary`` (and the same fields of a located ``sr``
sample) are (B, Q, 3) with the point axis second.
"""
from __future__ import annotations

from dataclasses import is_dataclass, replace
from typing import Any

import torch

from data_pipelines.errors import UserError

DEFAULT_MEMORY_GIB = 2.0
CHUNK_SHARE = 0.25          # of the memory limit, for one chunk's activations (model, code, outputs: the rest)
CHUNK_BYTES_MAX = 32 * 2**20   # a chunk's activations at most this (speed; see chunk_length)
POINT_AXIS_SECOND = ("tri", "bary")


def _name(model) -> str:
    return str(getattr(model, "method_name", type(model).__name__))


def check_decodable(model) -> None:
    """UserError unless ``model`` decodes at arbitrary query points (``continuous``)."""
    if not bool(getattr(model, "continuous", False)) or not hasattr(model, "decode"):
        raise UserError(f"method {_name(model)}: has no arbitrary-resolution decoding (its outputs exist only at "
                        "the template's vertices); use a continuous method (sis, sis_local, sis_wo_fusion, tdeform)")


def _batch_size(code) -> int:
    z = code["z"] if isinstance(code, dict) else code
    return int(z.shape[0])


def _fields(query: dict):
    """(key, tensor, point axis) of every tensor of ``query`` (``sr`` sample fields included)."""
    for k, v in query.items():
        if k == "sr":
            get = (lambda f: v.get(f)) if isinstance(v, dict) else (lambda f: getattr(v, f, None))
            for f in ("tri", "bary", "query_ids"):
                t = get(f)
                if t is not None:
                    yield f"sr.{f}", torch.as_tensor(t), 1 if f in POINT_AXIS_SECOND else 0
        elif torch.is_tensor(v) or hasattr(v, "__array__"):
            yield k, torch.as_tensor(v), 1 if k in POINT_AXIS_SECOND else 0


def query_points(query: dict) -> int:
    """Number of query points Q of a query dict."""
    for k in ("part", "sphere", "xyz"):
        if k in query:
            return int(torch.as_tensor(query[k]).shape[0])
    raise UserError("decode: a query needs 'part' and 'sphere' (query_from_sphere) or 'xyz' (query_from_faces)")


def check_query(query: dict) -> int:
    """Q, after refusing non-finite values and fields whose point axis is not Q long."""
    Q = query_points(query)
    for k, t, ax in _fields(query):
        if t.dim() <= ax or t.shape[ax] != Q:
            raise UserError(f"decode: query field '{k}' has shape {tuple(t.shape)}, expected {Q} points along axis {ax}")
        if t.is_floating_point() and not torch.isfinite(t).all():
            bad = int((~torch.isfinite(t)).reshape(*t.shape[:ax + 1], -1).any(-1).sum())
            raise UserError(f"decode: query field '{k}' has non-finite values ({bad} of {Q} points are NaN or Inf)")
    return Q


def bytes_per_query_point(model, batch_size: int = 1) -> int:
    """Estimated activation bytes one query point costs in ``model.decode`` (no_grad): per
    GroupedMLP, input + three hidden activations of the widest (padded) layer, fp32, per mesh."""
    from .blocks.mlp import GroupedMLP

    worst = 0
    for m in model.modules():
        if isinstance(m, GroupedMLP):
            worst = max(worst, 2 * m.in_dim + 3 * (m.width + m.pad) + m.out_dim)
    return 4 * batch_size * max(worst, 64) + 64        # + per-point index / output bookkeeping


def chunk_length(model, batch_size: int, memory_gib: float = DEFAULT_MEMORY_GIB) -> int:
    """Query points per decode call: the memory limit's share (``CHUNK_SHARE``), and at most
    ``CHUNK_BYTES_MAX`` of activations — past that, every layer's output is a fresh ``mmap`` that
    the decode page-faults in again (glibc serves blocks above 32 MiB that way) and that falls out of
    cache. Measured (2·10^5 points, 2 threads, AMD EPYC, glibc's default allocator; results/perf.md
    item 13): SIS 1.40× and SIS local 1.93× the points per second of memory-limited chunks
    (134,892 / 96,908 points); caps of 8–32 MiB were alike, 64 MiB already slower."""
    return _chunk_for(bytes_per_query_point(model, batch_size), memory_gib)


def _chunk_for(per_point_bytes: int, memory_gib: float) -> int:
    return max(1, min(int(CHUNK_SHARE * memory_gib * 2**30 // per_point_bytes), CHUNK_BYTES_MAX // per_point_bytes))


def slice_query(query: dict, a: int, b: int) -> dict:
    """Query points a:b of ``query`` (other entries unchanged)."""
    out: dict[str, Any] = {}
    for k, v in query.items():
        if k == "sr":
            if is_dataclass(v):
                out[k] = replace(v, tri=v.tri[:, a:b], bary=v.bary[:, a:b], query_ids=v.query_ids[a:b])
            else:
                out[k] = {**v, **{f: (v[f][:, a:b] if f in POINT_AXIS_SECOND else v[f][a:b])
                                  for f in ("tri", "bary", "query_ids") if f in v}}
        elif torch.is_tensor(v) or hasattr(v, "__array__"):
            t = torch.as_tensor(v)
            out[k] = t[:, a:b] if k in POINT_AXIS_SECOND else t[a:b]
        else:
            out[k] = v
    return out


def decode_chunked(model, code, query: dict, chunk: int | str | None = "auto",
                   memory_gib: float = DEFAULT_MEMORY_GIB) -> torch.Tensor:
    """``model.decode(code, query)`` → (B, Q, 3), ``chunk`` query points at a time.

    ``chunk``: ``"auto"``/None (from ``memory_gib``), a positive int, or 0 = one unchunked call.
    Errors (UserError): a method without arbitrary-resolution decoding; a non-finite query field;
    a request (unchunked, or with the given chunk) whose activations are estimated above
    ``memory_gib``."""
    check_decodable(model)
    Q = check_query(query)
    B = _batch_size(code)
    per = bytes_per_query_point(model, B)
    limit = float(memory_gib) * 2**30
    if chunk in (None, "auto"):
        chunk = _chunk_for(per, memory_gib)
    chunk = int(chunk)
    if chunk < 0:
        raise UserError(f"decode: chunk={chunk}: use a positive number of query points, 0 (no chunking) or auto")
    span = Q if chunk == 0 else min(chunk, Q)
    if span * per > limit:
        what = "unchunked" if chunk == 0 else f"in chunks of {chunk:,} points"
        raise UserError(f"decode: {Q:,} query points × {B} mesh(es) {what} need ~{span * per / 2**30:.1f} GiB of "
                        f"activations, above the memory limit of {memory_gib:g} GiB; decode in chunks "
                        f"(chunk=auto: {_chunk_for(per, memory_gib):,} points) or raise the limit")
    if chunk == 0 or chunk >= Q:
        return model.decode(code, query)
    outs = [model.decode(code, slice_query(query, a, min(a + chunk, Q))) for a in range(0, Q, chunk)]
    return torch.cat(outs, dim=1)


def random_sphere_query(context, n: int, seed: int = 0) -> dict:
    """``n`` uniformly random unit directions, assigned to parts in proportion to their vertex
    counts (``query_from_sphere``): the random-point queries of the decode-scaling measurement."""
    g = torch.Generator().manual_seed(int(seed))
    sizes = torch.tensor(context.part_sizes, dtype=torch.float64)
    counts = torch.floor(sizes / sizes.sum() * n).long()
    counts[0] += n - int(counts.sum())
    part = torch.repeat_interleave(torch.arange(len(counts)), counts)
    s = torch.randn(n, 3, generator=g, dtype=torch.float64)
    return context.query_from_sphere(s / s.norm(dim=1, keepdim=True), part)


def growth_exponent(n, seconds) -> float | None:
    """Least-squares slope of log(seconds) against log(n)."""
    if len(n) < 2:
        return None
    import numpy as np

    return float(np.polyfit(np.log(np.asarray(n, float)), np.log(np.asarray(seconds, float)), 1)[0])


__all__ = ["decode_chunked", "check_decodable", "check_query", "bytes_per_query_point", "chunk_length",
           "slice_query", "random_sphere_query", "growth_exponent", "DEFAULT_MEMORY_GIB"]
