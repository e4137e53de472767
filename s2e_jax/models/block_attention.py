"""A one-block fused attention kernel in Pallas (``model.attention=pallas_block``).

For the shapes of the S2E model's attentions, at most 128 queries and 128 keys: each
``(batch, head)`` program holds all its queries and all its keys in one tile each, so the
softmax is exact in one pass (no running maximum) and the backward needs no second kernel.
The tiles are powers of two (Triton's); a sequence shorter than its tile (91 memory tokens in
a 128-key tile) is read through masked loads and written through masked stores, so, unlike
Pallas' library ``mha`` (``policy.pallas_attention``), nothing is copied to a padded buffer.

``[B, Q, H, D]`` queries, ``[B, K, H, D]`` keys and values, an optional key mask ``[B, K]``
(True: attend) -> ``[B, Q, H, D]``; ``D`` up to 256 (one that is not a power of two, the
`paper` model's 96, reads and writes its tile's columns masked too). A query whose keys are all
masked stays finite (its logits are all equal: a uniform average over its tile). Off a GPU
the kernels run in Pallas' interpreter (slow; for tests).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jp

_MASKED = -1e30     # a masked logit (finite, so that a fully masked row stays finite)


def _tile(n: int) -> int:
    return max(16, 1 << (n - 1).bit_length())


def supports(q: int, k: int, head_dim: int) -> bool:
    """Whether :func:`block_attention` takes ``q`` queries, ``k`` keys and ``head_dim``: each
    sequence in one tile of at most 128, the head dimension in one tile of at most 256."""
    return 0 < q <= 128 and 0 < k <= 128 and 0 < head_dim <= 256


def _pl():
    from jax.experimental import pallas  # imported on first use: model code need not load it

    return pallas


def _gpu():
    from jax.experimental.pallas import triton as plgpu

    return plgpu


def _valid(rows, n, cols, d):
    """``[rows, 1]`` (``d`` fills its tile) or ``[rows, cols]``: inside the array."""
    valid = (jp.arange(rows) < n)[:, None]
    return valid if cols == d else valid & (jp.arange(cols) < d)[None, :]


def _load(ref, rows, n, d):
    """A ``[tile, tile_D]`` block of ``n`` real rows and ``d`` real columns; the rest
    (outside the array) read as 0."""
    return _gpu().load(ref, mask=_valid(rows, n, ref.shape[-1], d), other=0.0)


def _store(ref, x, n, d):
    _gpu().store(ref, x.astype(ref.dtype), mask=_valid(x.shape[0], n, x.shape[1], d))


def _dot(a, b):
    """``a @ b`` in float32 accumulation (Triton's ``tl.dot``)."""
    plgpu = _gpu()
    dot = getattr(plgpu, "dot", None) or _pl().dot
    return dot(a, b)


def _logits(q, k, keep, scale):
    """Logits ``[tq, tk]`` of the tiles in float32, the masked and outside keys at
    ``_MASKED``."""
    s = _dot(q, k.T).astype(jp.float32) * scale
    return jp.where(keep[None, :], s, _MASKED)


def _probs(q, k, keep, scale):
    """:func:`_logits`' softmax ``[tq, tk]`` and its log-normaliser ``[tq]``."""
    s = _logits(q, k, keep, scale)
    m = jp.max(s, axis=1)
    p = jp.exp(s - m[:, None])
    total = jp.sum(p, axis=1)
    return p / total[:, None], m + jp.log(total)


def _keep(mask_ref, tk, nk):
    inside = jp.arange(tk) < nk
    if mask_ref is None:
        return inside
    m = _gpu().load(mask_ref, mask=inside, other=0)
    return inside & (m != 0)


def _forward_kernel(q_ref, k_ref, v_ref, *rest, scale, nq, nk, d, masked):
    mask_ref = rest[0] if masked else None
    o_ref, lse_ref = rest[-2:]
    tq, tk = q_ref.shape[0], k_ref.shape[0]
    q, k, v = _load(q_ref, tq, nq, d), _load(k_ref, tk, nk, d), _load(v_ref, tk, nk, d)
    p, lse = _probs(q, k, _keep(mask_ref, tk, nk), scale)
    _store(o_ref, _dot(p.astype(v.dtype), v), nq, d)
    _gpu().store(lse_ref, lse, mask=jp.arange(tq) < nq)


def _backward_kernel(q_ref, k_ref, v_ref, *rest, scale, nq, nk, d, masked, kv_grad):
    mask_ref = rest[0] if masked else None
    if kv_grad:
        o_ref, do_ref, lse_ref, dq_ref, dk_ref, dv_ref = rest[-6:]
    else:
        o_ref, do_ref, lse_ref, dq_ref = rest[-4:]
    tq, tk = q_ref.shape[0], k_ref.shape[0]
    q, k, v = _load(q_ref, tq, nq, d), _load(k_ref, tk, nk, d), _load(v_ref, tk, nk, d)
    o, do = _load(o_ref, tq, nq, d), _load(do_ref, tq, nq, d)
    lse = _gpu().load(lse_ref, mask=jp.arange(tq) < nq, other=0.0)
    s = _logits(q, k, _keep(mask_ref, tk, nk), scale)
    rows = (jp.arange(tq) < nq)[:, None]
    p = jp.where(rows, jp.exp(s - lse[:, None]), 0.0)                      # [tq, tk]
    dp = _dot(do, v.T).astype(jp.float32)                                  # [tq, tk]
    delta = jp.sum(o.astype(jp.float32) * do.astype(jp.float32), axis=1)   # [tq]
    ds = (p * (dp - delta[:, None]) * scale).astype(q.dtype)
    _store(dq_ref, _dot(ds, k), nq, d)
    if kv_grad:
        _store(dk_ref, _dot(ds.T, q), nk, d)
        _store(dv_ref, _dot(p.T.astype(do.dtype), do), nk, d)              # [tk, D]


def _specs(q, k, d, masked):
    pl = _pl()
    tq, tk, td = _tile(q), _tile(k), _tile(d)
    qs = pl.BlockSpec((None, tq, None, td), lambda i, j: (i, 0, j, 0))
    ks = pl.BlockSpec((None, tk, None, td), lambda i, j: (i, 0, j, 0))
    ms = [pl.BlockSpec((None, tk), lambda i, j: (i, 0))] if masked else []
    lse = pl.BlockSpec((None, None, tq), lambda i, j: (i, j, 0))
    return qs, ks, ms, lse


def _interpret() -> bool:
    """Off a GPU, Pallas' interpreter (a test lowers for Triton on the CPU by patching it)."""
    return jax.default_backend() != "gpu"


def _params(q: int, k: int):
    """Triton's launch: 8 warps for a 128 x 128 tile of logits (the encoder's), else 4."""
    return _gpu().CompilerParams(num_warps=8 if _tile(q) * _tile(k) >= 128 * 128 else 4,
                                 num_stages=1)


def _forward(query, key, value, key_mask):
    b, q, h, d = query.shape
    k = key.shape[1]
    masked = key_mask is not None
    qs, ks, ms, lse_spec = _specs(q, k, d, masked)
    kernel = functools.partial(_forward_kernel, scale=d ** -0.5, nq=q, nk=k, d=d,
                               masked=masked)
    args = (query, key, value) + ((key_mask.astype(jp.int32),) if masked else ())
    out, lse = _pl().pallas_call(
        kernel, grid=(b, h), in_specs=[qs, ks, ks] + ms, out_specs=[qs, lse_spec],
        out_shape=[jax.ShapeDtypeStruct(query.shape, query.dtype),
                   jax.ShapeDtypeStruct((b, h, q), jp.float32)],
        compiler_params=_params(q, k), interpret=_interpret(),
        name="block_attention_forward")(*args)
    return out, lse


@jax.custom_vjp
def block_attention(query, key, value, key_mask=None):
    """Fused attention, one tile per sequence (module docstring); shapes as :func:`supports`.
    Differentiated where the keys and values are constants (a frozen projection of a
    constant memory: the RAM-PPO update's base cross-attentions), the backward computes and
    writes the query gradient alone."""
    return _forward(query, key, value, key_mask)[0]


def _fwd(query, key, value, key_mask):
    # symbolic zeros: each array argument comes as (value, perturbed)
    q, k, v = query.value, key.value, value.value
    m = None if key_mask is None else key_mask.value
    out, lse = _forward(q, k, v, m)
    kv_grad = () if (key.perturbed or value.perturbed) else None   # static, in the tree
    return out, (q, k, v, m, out, lse, kv_grad)


def _bwd(res, g):
    from jax.custom_derivatives import SymbolicZero

    query, key, value, key_mask, out, lse, kv_grad = res
    if isinstance(g, SymbolicZero):
        g = jp.zeros(out.shape, out.dtype)
    b, q, h, d = query.shape
    k = key.shape[1]
    masked = key_mask is not None
    kv = kv_grad is not None
    qs, ks, ms, lse_spec = _specs(q, k, d, masked)
    kernel = functools.partial(_backward_kernel, scale=d ** -0.5, nq=q, nk=k, d=d,
                               masked=masked, kv_grad=kv)
    args = ((query, key, value) + ((key_mask.astype(jp.int32),) if masked else ())
            + (out, g.astype(query.dtype), lse))
    grads = (query, key, value) if kv else (query,)
    outs = _pl().pallas_call(
        kernel, grid=(b, h), in_specs=[qs, ks, ks] + ms + [qs, qs, lse_spec],
        out_specs=[qs, ks, ks][:len(grads)],
        out_shape=[jax.ShapeDtypeStruct(x.shape, x.dtype) for x in grads],
        compiler_params=_params(q, k), interpret=_interpret(),
        name="block_attention_backward" if kv else "block_attention_backward_query")(*args)
    return (outs[0], outs[1], outs[2], None) if kv else (outs[0], None, None, None)


block_attention.defvjp(_fwd, _bwd, symbolic_zeros=True)
