"""Parameter budgets (SPEC §4.8): analytic counts and a solver for the free widths.

The paper's parameter column counts **decoder parameters only** (the shared LSA-Conv encoder,
821,332 on COMA, is excluded — the reference code's counting, reference_code.md §3.3);
``params.count: total`` makes the target apply to encoder + decoder instead.
Targets: face 378,000 and body 547,000 (paper Table I) for the four Table I methods ``sis``,
``lsa_small``, ``feastnet``, ``tdeform``; each decoder must land within ±1 %. ``params.budget``
overrides the target; ``params.scale`` scales the paper's (the ``quick`` profile: 1/8).

Free widths and the fixed parts of each decoder (defaults per dataset family):
* ``sis``: per-part MLP depths fixed by the layout (face: the head D5, the smaller parts D3 at
  80/256 of its width — the reference code's COMA head/eyes; body: 6 parts at one width, 4 D5 and
  2 D4 — the paper's "131 channels, 5 or 6 layers" —: head, torso and the larger mirror pair; 10
  parts as in the reference code: head and torso D5, the rest D4; parts chosen by name, mirror
  pairs alike, by size where the data names no parts); free: the width W (smaller parts
  round(W·ratio)).
* ``tdeform``: depth fixed (face 6, body 8, as the reference code); free: W.
* ``lsa_small``: channels [128, c1, 32, 32, 16, 3] (face, c1 = 64) / [128, c1, 64, 32, 16, 3]
  (body, c1 = 92); ``feastnet``: [128, c1, 64, 48, 32, 3] (the reference's feast list, c1 = 88);
  free: c1 — when c1 alone cannot reach the target (small budgets, templates with fewer levels,
  which use [c0, last L middle channels, 3]) every channel is scaled by a common factor α and
  one channel is re-tuned (``solve_channels``).
* ``tdeform`` on small budgets, where one width step exceeds ±1 %: the nearest depth that fits.
* ``sis`` likewise: single parts' widths are re-tuned, smallest part first.
Among the widths inside the tolerance the solver takes the count closest to the target.
Reference points (tests): 378,123 (LSA-small), 375,183 (TDeform D6 W260), 377,289 (SIS face),
547,074 (SIS body, 6 parts W131), 549,453 (TDeform D8 W270), encoder 821,332.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from data_pipelines.errors import UserError

from .blocks.decoder import decoder_channels
from .blocks.encoder import DEFAULT_CHANNELS, encoder_params
from .blocks.lsa_conv import lsa_small_params
from .blocks.mlp import mlp_params

PAPER_BUDGETS = {"face": 378_000, "body": 547_000}
TOLERANCE = 0.01
TABLE1_METHODS = ("sis", "lsa_small", "feastnet", "tdeform")
N_FOURIER = 40          # γ(θ̂, φ̂): 4 × 10 frequencies
FEAST_HEADS = 9

LSA_BASE = {"face": [128, 64, 32, 32, 16, 3], "body": [128, 92, 64, 32, 16, 3]}
FEAST_BASE = [128, 88, 64, 48, 32, 3]
TDEFORM_DEPTH = {"face": 6, "body": 8}
MAX_WIDTH = 8192


def resolve_target(family: str, budget: int | None = None, scale: float = 1.0) -> int | None:
    """The decoder (or total) parameter target: ``params.budget`` if set, else paper × scale."""
    if budget is not None:
        try:
            b = int(budget)
        except (TypeError, ValueError):
            raise UserError(f"params.budget: must be a positive integer, got {budget!r}") from None
        if b <= 0:
            raise UserError(f"params.budget: must be a positive integer, got {budget}")
        return b
    if family not in PAPER_BUDGETS:
        return None
    if not scale or scale <= 0:
        raise UserError(f"params.scale: must be > 0, got {scale}")
    return int(round(PAPER_BUDGETS[family] * float(scale)))


# ---------------------------------------------------------------------------------------------
# analytic counts
# ---------------------------------------------------------------------------------------------
def sis_decoder_params(depths: Sequence[int], widths: Sequence[int], latent: int = 64,
                       n_fourier: int = N_FOURIER) -> int:
    """Σ over parts of MLP(in = latent + n_fourier, D_p, W_p → 3) (paper Eq. 4; n_fourier = 4 ×
    ``method.n_freqs``, 40 by default)."""
    return sum(mlp_params(latent + n_fourier, d, w) for d, w in zip(depths, widths))


def tdeform_decoder_params(depth: int, width: int, latent: int = 64) -> int:
    return mlp_params(3 + latent, depth, width)


def lsa_small_decoder_params(level_sizes: Sequence[int], channels: Sequence[int], latent: int = 64) -> int:
    ch = decoder_channels(len(level_sizes), channels)
    L = len(level_sizes) - 1
    total = latent * (level_sizes[-1] + 1) * ch[0] + (level_sizes[-1] + 1) * ch[0]
    for i in range(L):
        total += lsa_small_params(ch[i], ch[i + 1], level_sizes[L - 1 - i])
    return total + lsa_small_params(ch[L], ch[L + 1], level_sizes[0])


def feast_params(c_in: int, c_out: int, heads: int = FEAST_HEADS) -> int:
    """``torch_geometric.nn.FeaStConv``: in·M·out + in·M + M + out."""
    return c_in * heads * c_out + c_in * heads + heads + c_out


def feastnet_decoder_params(level_sizes: Sequence[int], channels: Sequence[int], latent: int = 64,
                            heads: int = FEAST_HEADS) -> int:
    """FC to the coarsest level (no dummy row: PyG needs none) + FeaStConv per level."""
    ch = decoder_channels(len(level_sizes), channels)
    total = latent * level_sizes[-1] * ch[0] + level_sizes[-1] * ch[0]
    return total + sum(feast_params(ch[i], ch[i + 1], heads) for i in range(len(ch) - 1))


def mixer_params(n_parts: int, n_bases: int = 32, n_fourier: int = N_FOURIER) -> int:
    """Reference-code fusion: per part Linear(geo→n_bases) + Linear(geo→1), geo = 4·n_fourier + 3
    (163 at the default 40 features); one shared bank n_bases×4×4."""
    geo_dim = 4 * n_fourier + 3
    return n_parts * (geo_dim * n_bases + n_bases + geo_dim + 1) + n_bases * 16


def sis_local_dims(fusion: str, feat: int = 64) -> int:
    """Decoder input width of ``sis_local`` (without γ(q)): Eq. 6 (paper) / ẑ only / mixer."""
    return {"paper": 4 * feat + 3, "none": feat, "mixer": 4 * feat}[fusion]


def sis_local_params(dec_depths, dec_widths, enc_depths, enc_widths, fusion: str,
                     feat: int = 64, n_fourier: int = N_FOURIER, n_bases: int = 32) -> tuple[int, int]:
    """(decoder, total) of ``sis_local``: decoder = per-part decoders (+ mixer of ``n_bases``);
    total adds the per-part point encoders [γ (n_fourier), f1(xyz) (n_fourier)] → feat and
    f1 = Linear(3 → n_fourier)."""
    dec = sum(mlp_params(sis_local_dims(fusion, feat) + n_fourier, d, w) for d, w in zip(dec_depths, dec_widths))
    if fusion == "mixer":
        dec += mixer_params(len(dec_depths), n_bases, n_fourier)
    enc = sum(mlp_params(2 * n_fourier, d, w, feat) for d, w in zip(enc_depths, enc_widths))
    return dec, dec + enc + 3 * n_fourier + n_fourier


# ---------------------------------------------------------------------------------------------
# default layouts
# ---------------------------------------------------------------------------------------------
def _mirror_key(name: str) -> str:
    """A part name without its side (``left_arm`` / ``r_foot`` → ``arm`` / ``foot``)."""
    for side in ("left_", "right_", "l_", "r_"):
        if name.startswith(side):
            return name[len(side):]
    for side in ("_left", "_right", "_l", "_r"):
        if name.endswith(side):
            return name[: -len(side)]
    return name


def deep_parts(part_sizes: Sequence[int], n_deep: int, part_names: Sequence[str] | None = None,
               named: Sequence[str] = ("head", "torso")) -> list[int]:
    """The ``n_deep`` parts that get the deeper decoder: the parts named in ``named`` first (the
    reference code gives its DFAUST head and torso D5 by name), then the rest in order of size with
    mirror-image parts (``left_x`` / ``right_x``) taken together or not at all, so that a pair never
    gets two different decoders because one side has a few more vertices. Without names (or with
    names that do not match the parts): the ``n_deep`` largest parts."""
    sizes = np.asarray(part_sizes)
    names = [str(n).lower() for n in part_names] if part_names and len(part_names) == len(sizes) else []
    if not names:
        return sorted(int(p) for p in np.argsort(-sizes, kind="stable")[:n_deep])
    chosen = [i for w in named for i, n in enumerate(names) if n == w][:n_deep]
    groups: dict[str, list[int]] = {}
    for i, n in enumerate(names):
        if i not in chosen:
            groups.setdefault(_mirror_key(n), []).append(i)
    for g in sorted(groups.values(), key=lambda g: (-max(sizes[i] for i in g), g[0])):
        if len(chosen) + len(g) <= n_deep:
            chosen += g
    for p in np.argsort(-sizes, kind="stable"):        # odd leftovers: single parts by size
        if len(chosen) < n_deep and int(p) not in chosen:
            chosen.append(int(p))
    return sorted(chosen)


def sis_layout(part_sizes: Sequence[int], family: str,
               part_names: Sequence[str] | None = None) -> tuple[list[int], list[float]]:
    """Per-part (depths, width ratios) of the SIS decoders for a dataset family (see module doc).
    Body: 6 parts → head, torso and the larger mirror pair D5 (the paper's 4 × D5 + 2 × D4), 10
    parts → head and torso D5 (the reference code), the rest D4; face: the head (else the largest
    part) D5 at full width, the others D3 at 80/256 (the reference code's COMA eyes)."""
    P = len(part_sizes)
    if family == "body":
        n_deep = {6: 4, 10: 2}.get(P, int(math.ceil(P / 2)))
        depths = [4] * P
        for p in deep_parts(part_sizes, n_deep, part_names):
            depths[p] = 5
        return depths, [1.0] * P
    depths, ratios = [3] * P, [80 / 256] * P          # face / generic: COMA head + eyes
    head = deep_parts(part_sizes, 1, part_names, named=("head",))[0]
    depths[head], ratios[head] = 5, 1.0
    return depths, ratios


# The reference code's super-resolution layout (PaiNerf; shared notes reference_code.md §4.1), per part
# class: (encoder depth, encoder width, decoder depth, decoder width). COMA: head / eyes; DFAUST:
# head and torso / the other parts. At full width it is 3.7× (COMA) the paper's SIS local decoder.
REFERENCE_SR_LAYOUT = {
    "face": ((6, 256, 8, 256), (3, 128, 4, 128)),
    "body": ((6, 256, 6, 256), (4, 128, 4, 128)),
}


def reference_sr_layout(part_sizes: Sequence[int], family: str, target: int, fusion: str = "mixer",
                        feat: int = 64, part_names: Sequence[str] | None = None,
                        n_fourier: int = N_FOURIER, n_bases: int = 32
                        ) -> tuple[list[int], list[int], list[int], list[int]]:
    """(enc_depths, enc_widths, dec_depths, dec_widths) per part of the reference code's SIS local,
    its depths and width proportions kept and every width scaled by one factor so that the decoder
    count (``sis_local_params``, with ``fusion``) is closest to ``target`` — the budget of the
    paper's SIS local at the same profile, so the two protocols compare at one model size. The big
    class goes to the parts the code gives it by name (``part_names``: head; body: head and torso),
    else to the largest part (face) or the two largest (body)."""
    sizes = np.asarray(part_sizes)
    body = family == "body"
    big, small = REFERENCE_SR_LAYOUT["body" if body else "face"]
    wanted = ("head", "torso") if body else ("head",)
    bigs = deep_parts(sizes, len(wanted), part_names, named=wanted)
    cls = [big if p in bigs else small for p in range(len(sizes))]
    ed, dd = [c[0] for c in cls], [c[2] for c in cls]
    scaled = lambda ws, x: [max(1, int(round(w * x / big[3]))) for w in ws]  # noqa: E731
    ew, dw = [c[1] for c in cls], [c[3] for c in cls]
    count = lambda x: sis_local_params(dd, scaled(dw, x), ed, scaled(ew, x), fusion, feat,  # noqa: E731
                                       n_fourier, n_bases)[0]
    x = _best_int(count, int(target))
    return ed, scaled(ew, x), dd, scaled(dw, x)


@dataclass
class Solution:
    method: str
    widths: dict
    decoder_params: int
    target: int | None
    notes: list = field(default_factory=list)


def _check(method: str, count: int, target: int, smallest: int, largest: int) -> None:
    if abs(count - target) <= TOLERANCE * target:
        return
    if target * (1 + TOLERANCE) < smallest:
        raise UserError(f"params.budget: {target} is below the smallest possible {method} decoder "
                        f"({smallest} parameters at width 1); raise params.budget or params.budget_scale "
                        "(profile=paper: the paper's budgets)")
    if target * (1 - TOLERANCE) > largest:
        raise UserError(f"params.budget: {target} is above the largest {method} decoder the solver "
                        f"considers ({largest} parameters)")
    raise UserError(f"params.budget: no {method} width lands within ±1 % of {target} "
                    f"(closest: {count})")


def _best_int(fn: Callable[[int], int], target: int, lo: int = 1, hi: int = MAX_WIDTH) -> int:
    """Closest integer argument for a non-decreasing count function (binary search + neighbours)."""
    a, b = lo, hi
    while a < b:
        m = (a + b) // 2
        if fn(m) < target:
            a = m + 1
        else:
            b = m
    cands = [c for c in (a - 1, a, a + 1) if lo <= c <= hi]
    return min(cands, key=lambda c: (abs(fn(c) - target), c))


def solve_width_mlp(method: str, fn: Callable[[int], int], target: int) -> int:
    w = _best_int(fn, target)
    _check(method, fn(w), target, fn(1), fn(MAX_WIDTH))
    return w


def solve_channels(method: str, fn: Callable[[list], int], base: Sequence[int], target: int) -> list[int]:
    """Channels [c0, c1, …, c_L, 3] for a target count.

    1. c1 alone (the others at the reference values), if that lands inside the tolerance with c1
       within [½, 2]× its reference value (COMA → the reference list itself);
    2. else every channel scaled by a common factor α (proportions kept; closest count), then the
       single channel whose re-tuning needs the smallest relative change is re-tuned.
    """
    base = [int(c) for c in base]
    ok = lambda ch: abs(fn(ch) - target) <= TOLERANCE * target

    def retune(ch, i):
        def one(c):
            out = list(ch)
            out[i] = c
            return fn(out)
        out = list(ch)
        out[i] = _best_int(one, target)
        return out

    cand = retune(base, 1)
    if ok(cand) and 0.5 * base[1] <= cand[1] <= 2 * base[1]:
        return cand
    scaled = lambda a: [max(1, int(round(a * c))) for c in base[:-1]] + [base[-1]]
    grid = [a for a in np.geomspace(1 / 512, 64, 4000) if max(scaled(a)) <= MAX_WIDTH]
    alpha = min(grid, key=lambda a: (abs(fn(scaled(a)) - target), abs(math.log(a))))
    best = scaled(alpha)
    if not ok(best):
        options = [retune(best, i) for i in range(1, len(best) - 1)] + [retune(best, 0)]
        good = [o for o in options if ok(o)]
        if not good:   # other scales: scaled list + one re-tuned channel, nearest scale first
            for a in sorted(grid[::8], key=lambda a: abs(math.log(a / alpha))):
                good = [o for o in (retune(scaled(a), i) for i in range(len(best) - 1)) if ok(o)]
                if good:
                    best = scaled(a)
                    break
        if good:
            best = min(good, key=lambda o: max(abs(o[i] - best[i]) / best[i] for i in range(len(o))))
        else:
            best = min(options, key=lambda o: abs(fn(o) - target))
    smallest = fn([1] * (len(base) - 1) + [base[-1]])
    largest = fn([min(MAX_WIDTH, 64 * c) for c in base[:-1]] + [base[-1]])
    _check(method, fn(best), target, smallest, largest)
    return best


def decoder_target(target: int | None, count: str, level_sizes: Sequence[int], latent: int = 64,
                   encoder_ch: Sequence[int] = DEFAULT_CHANNELS, method: str = "") -> int | None:
    """Turn a ``params.count`` target into a decoder-only target (total → subtract the encoder)."""
    if target is None:
        return None
    if count == "decoder":
        return int(target)
    if count != "total":
        raise UserError(f"params.count: unknown value {count!r} (expected 'decoder' or 'total')")
    enc = encoder_params(level_sizes, latent, encoder_ch)
    if target - enc <= 0:
        raise UserError(f"params.budget: total budget {target} is below the shared encoder's "
                        f"{enc} parameters ({method})")
    return int(target - enc)


def solve_sis(part_sizes: Sequence[int], family: str, target: int | None, latent: int = 64,
              depths: Sequence[int] | None = None, ratios: Sequence[float] | None = None,
              width: int | None = None, part_names: Sequence[str] | None = None,
              n_fourier: int = N_FOURIER) -> tuple[list[int], list[int]]:
    d0, r0 = sis_layout(part_sizes, family, part_names)
    depths = list(depths) if depths is not None else d0
    ratios = list(ratios) if ratios is not None else r0
    if len(depths) != len(part_sizes) or len(ratios) != len(part_sizes):
        raise UserError(f"method.depths/width_ratios: {len(depths)}/{len(ratios)} entries for a "
                        f"template with {len(part_sizes)} parts")
    widths_of = lambda w: [max(1, int(round(w * r))) for r in ratios]
    if width is not None or target is None:
        w = width if width is not None else (131 if family == "body" else 256)
        return depths, widths_of(int(w))
    count = lambda ws: sis_decoder_params(depths, ws, latent, n_fourier)
    w = _best_int(lambda w: count(widths_of(w)), target)
    widths = widths_of(w)
    # the common width's step can exceed ±1 % on small budgets: re-tune the width of one class of
    # parts with equal (depth, ratio) — smallest class first, so parts of equal shape stay batched —
    # then, if still needed, of single parts (smallest first), until inside the tolerance
    classes: dict = {}
    for p in range(len(depths)):
        classes.setdefault((depths[p], ratios[p]), []).append(p)
    size = lambda ps: sum(part_sizes[p] for p in ps)
    candidates = sorted(classes.values(), key=size)
    candidates += [[int(p)] for p in np.argsort(np.asarray(part_sizes), kind="stable")]
    for ps in candidates:
        if abs(count(widths) - target) <= TOLERANCE * target:
            break
        def one(x, ps=ps):
            ws = list(widths)
            for p in ps:
                ws[p] = x
            return count(ws)
        x = _best_int(one, target)
        if abs(one(x) - target) < abs(count(widths) - target):
            for p in ps:
                widths[p] = x
    _check("sis", count(widths), target, count([1] * len(depths)), count([MAX_WIDTH] * len(depths)))
    return depths, widths


def solve_tdeform(target: int, depth: int, latent: int = 64, depth_free: bool = True) -> tuple[int, int]:
    """(depth, width): width for the family depth; when its step misses ±1 % (small budgets), the
    nearest depth (2..12) whose best width lands inside the tolerance."""
    fn = lambda d: (lambda w: tdeform_decoder_params(d, w, latent))
    w = _best_int(fn(depth), target)
    if abs(fn(depth)(w) - target) <= TOLERANCE * target or not depth_free:
        _check("tdeform", fn(depth)(w), target, fn(depth)(1), fn(depth)(MAX_WIDTH))
        return depth, w
    for d in sorted(range(2, 13), key=lambda d: (abs(d - depth), d)):
        wd = _best_int(fn(d), target)
        if abs(fn(d)(wd) - target) <= TOLERANCE * target:
            return d, wd
    _check("tdeform", fn(depth)(w), target, fn(2)(1), fn(12)(MAX_WIDTH))
    return depth, w


def solve_sis_local_matched(depths: Sequence[int], widths: Sequence[int], fusion: str, reference: str = "paper",
                            feat: int = 64, n_fourier: int = N_FOURIER, n_bases: int = 32
                            ) -> tuple[list[int], int]:
    """(widths, target): decoder widths for ``sis_local`` with ``fusion`` whose decoder count matches
    the ``reference`` fusion's at (``depths``, ``widths``) — the budget-matched ablation (issue 10):
    SIS w/o's 104-wide input has a smaller first layer than the fused 299-wide one, so at equal
    widths its decoder is about half the size. Widths scale by a common factor (proportions kept),
    then single parts (narrowest first) are re-tuned until inside ±1 %."""
    depths, widths = [int(d) for d in depths], [int(w) for w in widths]
    target = sis_local_params(depths, widths, depths, widths, reference, feat, n_fourier, n_bases)[0]
    count = lambda ws: sis_local_params(depths, ws, depths, widths, fusion, feat, n_fourier, n_bases)[0]
    wmax = max(widths)
    scaled = lambda x: [max(1, int(round(w * x / wmax))) for w in widths]
    out = scaled(_best_int(lambda x: count(scaled(x)), target))
    for p in np.argsort(np.asarray(widths), kind="stable"):
        if abs(count(out) - target) <= TOLERANCE * target:
            break
        def one(x, p=int(p)):
            ws = list(out)
            ws[p] = x
            return count(ws)
        x = _best_int(one, target)
        if abs(one(x) - target) < abs(count(out) - target):
            out[int(p)] = x
    _check(f"sis_local (fusion={fusion}, budget-matched)", count(out), target,
           count([1] * len(depths)), count([MAX_WIDTH] * len(depths)))
    return out, int(target)


def hidden_widths(model) -> dict[str, list[int]]:
    """Hidden layer widths of a built method, by the attribute that sets them: ``widths`` /
    ``enc_widths`` (SIS family, per part), ``width`` (TDeform), ``channels`` without its last entry
    (LSA-small, FeaStNet: the last is the 3 output coordinates)."""
    out = {}
    for key in ("widths", "enc_widths", "width", "channels"):
        v = getattr(model, key, None)
        if v is None:
            continue
        ws = [int(v)] if isinstance(v, (int, np.integer)) else [int(x) for x in v]
        out[key] = ws[:-1] if key == "channels" else ws
    return out


def check_min_channels(model, minimum: int) -> None:
    """``params.min_channels``: refuse a model with a hidden layer narrower than ``minimum``."""
    for key, ws in hidden_widths(model).items():
        if ws and min(ws) < minimum:
            name = getattr(model, "method_name", type(model).__name__)
            raise UserError(f"params.min_channels={minimum}: {name} has a {min(ws)}-channel layer at this "
                            f"budget ({key}={ws}); raise params.budget_scale (or params.budget)")
