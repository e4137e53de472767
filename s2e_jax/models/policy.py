"""The anchor-GMM transformer policy (S2E): visual tokens -> encoder -> anchor-query decoder.

Tokens: the past ``context`` frames (one pooled token each), the current frame as
``patch_grid**2`` grid-pooled tokens, the goal point through an MLP (one token) and the goal
image as ``goal_grid**2`` tokens. A transformer encoder fuses them; the decoder's queries are
the M anchor embeddings, its keys/values the encoder outputs. After every decoder layer a
head predicts the mode scores, the Gaussian mixture over the normalised trajectory shape
(per mode and waypoint: mu_x, mu_y, log sigma_x, log sigma_y, rho) and a positive velocity
scale per mode; the metric trajectory is ``shape * scale * spacing``.

The visual encoder (``visual_encoder``: frames -> feature maps) is a CNN or ViT trained with
the policy, or EfficientNet-Lite0 with ImageNet weights (``cfg.encoder="efficientnet_lite0"``,
or beside the CNN: ``"cnn+efficientnet_lite0"``, the two maps concatenated):
:func:`pretrained_encoder` reads its parameters from ``cfg.encoder_weights``, and unless
``cfg.encoder_trainable`` it is frozen (a ``stop_gradient`` on its output, and
:func:`frozen_mask` keeps it out of the optimizer); its BatchNorm statistics never train.

Every cross-attention is a :class:`CrossAttention` named ``cross_attn``; with
``cfg.ram`` the decoder adds the residual attention module beside it (``ram``), so pretrained
parameters load unchanged and only the new branch is new.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jp
from flax import linen as nn

from s2e_jax.config import ConfigError
from s2e_jax.models import block_attention
from s2e_jax.models.config import GoalMode, ModelConfig, _packaged_hint
from s2e_jax.models.efficientnet import EfficientNetLite0, load_params

NEG = -1e9


def compute_dtype(cfg: ModelConfig):
    """The dtype of the policy body's computation: ``cfg.dtype`` (parameters stay float32)."""
    return jp.bfloat16 if cfg.dtype == "bfloat16" else jp.float32


class CNNEncoder(nn.Module):
    """Frames ``[N, H, W, 3] uint8`` -> feature map ``[N, h, w, C]`` (stride-2 conv stages)."""

    cfg: ModelConfig

    @nn.compact
    def __call__(self, frames: jax.Array) -> jax.Array:
        dt = compute_dtype(self.cfg)
        # the norm's output in the compute dtype (its statistics stay float32): a float32
        # output doubles the memory traffic of the largest maps in bf16 training
        norm_dtype = dt if self.cfg.norm_dtype == "compute" else jp.float32
        pad = "SAME" if self.cfg.conv_padding == "same" else ((1, 1), (1, 1))
        x = frames.astype(dt) / 127.5 - 1.0
        for i, w in enumerate(self.cfg.cnn_widths):
            x = nn.Conv(w, (3, 3), strides=(2, 2), padding=pad, dtype=dt, name=f"down{i}")(x)
            x = nn.gelu(nn.GroupNorm(num_groups=min(8, w), dtype=norm_dtype,
                                     name=f"norm{i}")(x))
            x = nn.Conv(w, (3, 3), dtype=dt, name=f"conv{i}")(x)
            x = nn.gelu(x)
        return x


class ViTEncoder(nn.Module):
    """Frames ``[N, H, W, 3] uint8`` -> patch-token map ``[N, H/p, W/p, d]`` (a plain ViT).

    The slot where a pretrained DINO-style ViT loads: same input, same output layout.
    """

    cfg: ModelConfig

    @nn.compact
    def __call__(self, frames: jax.Array) -> jax.Array:
        c = self.cfg
        x = frames.astype(compute_dtype(c)) / 127.5 - 1.0
        x = nn.Conv(c.d_model, (c.vit_patch, c.vit_patch), strides=(c.vit_patch, c.vit_patch),
                    dtype=compute_dtype(c), name="patch_embed")(x)
        n, h, w, d = x.shape
        tokens = x.reshape(n, h * w, d)
        tokens = tokens + self.param("pos_embed", nn.initializers.normal(0.02), (h * w, d))
        mask = jp.ones((n, h * w), bool)
        for i in range(c.vit_layers):
            tokens = EncoderLayer(c, name=f"block{i}")(tokens, mask)
        return nn.LayerNorm(name="norm")(tokens).reshape(n, h, w, d)


class CNNPlusPretrained(nn.Module):
    """``encoder=cnn+efficientnet_lite0``: the trained CNN's map ``[N, h, w, C1]`` and
    EfficientNet-Lite0's at ``effnet_features`` ``[N, h, w, C2]`` concatenated on the
    channels (parameters ``cnn`` and ``effnet``; the second frozen unless
    ``encoder_trainable``)."""

    cfg: ModelConfig

    @nn.compact
    def __call__(self, frames: jax.Array) -> jax.Array:
        c = self.cfg
        a = CNNEncoder(c, name="cnn")(frames)
        b = EfficientNetLite0(c.effnet_features, compute_dtype(c), frozen=not c.encoder_trainable,
                              name="effnet")(frames)
        return jp.concatenate([a, b.astype(a.dtype)], -1)


PRETRAINED = ("efficientnet_lite0", "cnn+efficientnet_lite0")   # encoders with ImageNet weights


def visual_encoder(cfg: ModelConfig) -> nn.Module:
    """The module ``cfg.encoder`` names: ``[N, H, W, 3] uint8`` -> ``[N, h, w, C]``."""
    if cfg.encoder == "cnn":
        return CNNEncoder(cfg)
    if cfg.encoder == "vit":
        return ViTEncoder(cfg)
    if cfg.encoder == "cnn+efficientnet_lite0":
        return CNNPlusPretrained(cfg)

    return EfficientNetLite0(cfg.effnet_features, compute_dtype(cfg),
                             frozen=not cfg.encoder_trainable)


def pretrained_encoder(cfg: ModelConfig) -> dict | None:
    """The visual encoder's parameters read from ``cfg.encoder_weights`` (None for an encoder
    trained from scratch). Raises :class:`~s2e_jax.config.ConfigError` without a weights file,
    or when it lacks a tensor or holds one of another shape (naming the key and both shapes);
    nothing is compiled. For ``cnn+efficientnet_lite0``: ``{"effnet": ...}``, the part of the
    encoder it replaces."""
    if cfg.encoder not in PRETRAINED:
        return None
    if not cfg.encoder_weights:
        raise ConfigError(f"model.encoder={cfg.encoder} needs model.encoder_weights=PATH"
                          + _packaged_hint())
    try:
        p = load_params(cfg.encoder_weights, cfg.effnet_features)
        return {"effnet": p} if cfg.encoder == "cnn+efficientnet_lite0" else p
    except ConfigError as e:
        raise ConfigError(f"model.encoder_weights: {e}") from None


def with_encoder(params: dict, encoder: dict | None) -> dict:
    """``params`` (of :class:`S2EPolicy`, or any tree holding one under ``base``) with the
    visual encoder's parameters replaced by ``encoder`` (unchanged for None)."""
    if encoder is None:
        return params
    if "visual_encoder" not in params:
        return dict(params, base=with_encoder(params["base"], encoder))
    enc = dict(params["visual_encoder"])
    for k, v in encoder.items():         # all of it, or a part (cnn+efficientnet_lite0: effnet)
        if k not in enc or jax.tree.structure(v) != jax.tree.structure(enc[k]):
            raise ValueError(f"the pretrained encoder's {k!r} tree differs from the model's")
        enc[k] = jax.tree.map(jp.asarray, v)
    return dict(params, visual_encoder=enc)


def frozen_mask(params, cfg: ModelConfig):
    """Which leaves of ``params`` never train (True): the whole pretrained visual encoder
    unless ``cfg.encoder_trainable``, else its BatchNorm statistics. None when nothing is
    frozen (the CNN and ViT encoders); with ``cnn+efficientnet_lite0`` only its ``effnet``
    part."""
    if cfg.encoder not in PRETRAINED:
        return None

    def label(path, _):
        keys = [getattr(p, "key", str(p)) for p in path]
        if "visual_encoder" not in keys:
            return False
        if cfg.encoder == "cnn+efficientnet_lite0" and "effnet" not in keys:
            return False
        return not cfg.encoder_trainable or keys[-1] in ("mean", "var")

    return jax.tree_util.tree_map_with_path(label, params)


def grid_pool(fmap: jax.Array, grid: int) -> jax.Array:
    """Average-pool ``[N, h, w, C]`` to ``[N, grid*grid, C]``."""
    n, h, w, c = fmap.shape
    x = fmap.reshape(n, grid, h // grid, grid, w // grid, c).mean((2, 4))
    return x.reshape(n, grid * grid, c)


class MLP(nn.Module):
    features: tuple[int, ...]
    dtype: jp.dtype = jp.float32

    @nn.compact
    def __call__(self, x):
        for i, f in enumerate(self.features):
            x = nn.Dense(f, dtype=self.dtype, name=f"dense{i}")(x)
            if i < len(self.features) - 1:
                x = nn.gelu(x)
        return x


def _pow2(n: int) -> bool:
    return n > 0 and n & (n - 1) == 0


def pallas_supports(q: int, k: int, head_dim: int, self_attention: bool = False) -> bool:
    """Whether :func:`pallas_attention` takes ``q`` queries, ``k`` keys and ``head_dim``
    (Triton's tiles: powers of two from 16; one block of at most 128 queries; a
    cross-attention no more queries than keys, a self-attention ``q == k``, padded to a
    power of two)."""
    if not (_pow2(head_dim) and head_dim >= 16):
        return False
    if self_attention:
        return q == k and 16 <= 1 << (k - 1).bit_length() <= 128
    return _pow2(q) and 16 <= q <= 128 and q <= k


def pallas_attention(query, key, value, key_mask=None):
    """Attention through Pallas' fused flash kernel (``jax.experimental.pallas.ops.gpu.
    attention.mha``: Triton on a GPU, its interpreter elsewhere): ``[B, Q, H, D]`` queries,
    ``[B, K, H, D]`` keys and values -> ``[B, Q, H, D]``; the logits never reach memory.

    The kernel's backward takes the queries and keys in the same number of blocks, so both
    are one block, the keys padded to a power of two (``K = 91`` -> 128) and masked through
    the kernel's segment ids (a query attends to the keys of its own id; it reads the
    queries' ids from the keys' row). Without ``key_mask`` (a cross-attention, ``Q <= K``):
    1 for a real key, 0 for a pad, so the ``Q`` queries read the first, real, ids. With
    ``key_mask [B, K]`` (a self-attention, the queries at the keys' positions): the mask's
    tokens and the pads get 0, so a kept query attends to the kept keys only, exactly as
    with a key mask; the masked and padded query rows (they attend among themselves) are
    the ones no layer reads. Shapes as :func:`pallas_supports`."""
    from jax.experimental.pallas.ops.gpu.attention import BlockSizes, mha

    b, q, _, d = query.shape
    k = key.shape[1]
    kp = 1 << (k - 1).bit_length()
    pad = ((0, 0), (0, kp - k), (0, 0), (0, 0))
    seg = None
    if key_mask is not None:
        seg = jp.pad(key_mask.astype(jp.int32), ((0, 0), (0, kp - k)))
        query = jp.pad(query, pad)
    elif kp != k:
        seg = jp.broadcast_to((jp.arange(kp) < k).astype(jp.int32), (b, kp))
    if kp != k:
        key, value = jp.pad(key, pad), jp.pad(value, pad)
    qp = query.shape[1]
    blocks = BlockSizes(block_q=qp, block_k=min(kp, 128), block_q_dkv=qp, block_kv_dkv=kp,
                        block_q_dq=qp, block_kv_dq=kp)
    out = mha(query, key, value, seg, sm_scale=d ** -0.5, block_sizes=blocks,
              interpret=jax.default_backend() != "gpu")
    return out[:, :q]


def even_masked_attention(query, key, value, mask, implementation: str):
    """``jax.nn.dot_product_attention`` with a mask at even sequence lengths: cuDNN takes a
    mask only as a full ``[B, H, Q, K]`` bias, and then (training) only even lengths. Pads
    Q and K / V by one where odd (padded keys masked out, a padded query row masked as the
    last real one, then dropped), which leaves the outputs of the real rows unchanged.
    ``[B, Q, H, D]`` queries, ``[B, K, H, D]`` keys / values, mask broadcastable to
    ``[B, H, Q, K]`` -> ``[B, Q, H, D]``."""
    b, q, h, _ = query.shape
    k = key.shape[1]
    pq, pk = q % 2, k % 2
    seq = lambda x, n: jp.pad(x, ((0, 0), (0, n), (0, 0), (0, 0)))
    query, key, value = seq(query, pq), seq(key, pk), seq(value, pk)
    mask = jp.pad(jp.broadcast_to(mask, (b, h, q, k)), ((0, 0), (0, 0), (0, 0), (0, pk)))
    mask = jp.pad(mask, ((0, 0), (0, 0), (0, pq), (0, 0)), mode="edge")
    out = jax.nn.dot_product_attention(query, key, value, mask=mask,
                                       implementation=implementation)
    return out[:, :q]


def attend(cfg: ModelConfig, query, key, value, mask=None, self_attention: bool = False,
           dtype=None):
    """Multi-head attention of projected ``query [B, Q, h, e]``, ``key`` / ``value
    [B, K, h, e]`` with ``cfg.attention``'s kernel (``mask [B, 1, Q or 1, K]`` or None) ->
    ``[B, Q, h, e]``: ``flax``: Flax's einsum + softmax; ``xla`` / ``cudnn``:
    ``jax.nn.dot_product_attention``; ``pallas``: :func:`pallas_attention` for an unmasked
    attention, or a ``self_attention`` with a key mask ``[B, 1, 1, K]``, whose shapes suit
    it; XLA's kernel elsewhere; ``pallas_block``: :mod:`s2e_jax.models.block_attention` for
    every attention without a mask or with a key mask, up to 128 queries and keys."""
    if cfg.attention == "flax":
        return nn.dot_product_attention(query, key, value, mask=mask, dtype=dtype)
    impl = "xla" if cfg.attention in ("pallas", "pallas_block") else cfg.attention
    q, k, d = query.shape[1], key.shape[1], query.shape[3]
    if cfg.attention == "pallas_block" and block_attention.supports(q, k, d):
        if mask is None:
            return block_attention.block_attention(query, key, value)
        if mask.shape[1:3] == (1, 1):          # a key mask [B, 1, 1, K]
            keys = jp.broadcast_to(mask[:, 0, 0], (query.shape[0], k))
            return block_attention.block_attention(query, key, value, keys)
    if cfg.attention == "pallas":
        if mask is None and pallas_supports(q, k, d):
            return pallas_attention(query, key, value)
        if (self_attention and mask is not None and mask.shape[1:3] == (1, 1)
                and pallas_supports(q, k, d, self_attention=True)):
            return pallas_attention(query, key, value,
                                    key_mask=jp.broadcast_to(mask[:, 0, 0], (query.shape[0], k)))
    if mask is None:
        return jax.nn.dot_product_attention(query, key, value, implementation=impl)
    if impl == "cudnn":
        return even_masked_attention(query, key, value, mask, impl)
    # XLA's kernel takes the mask as it is ([B, 1, 1, K] broadcasts): no padding
    return jax.nn.dot_product_attention(query, key, value, mask=mask, implementation=impl)


def attention(cfg: ModelConfig, num_heads: int, name: str,
              self_attention: bool = False) -> nn.Module:
    """Multi-head attention (Flax's parameters: ``query`` / ``key`` / ``value`` / ``out``)
    with :func:`attend`'s kernel; :class:`LeanAttention` (the same parameters and maths)
    with ``cfg.attention_bias="outputs"``. Called as ``(inputs_q, inputs_kv, mask=None)``."""
    if cfg.attention_bias == "outputs":
        return LeanAttention(cfg, num_heads, self_attention, name=name)
    if cfg.attention == "flax":
        return nn.MultiHeadDotProductAttention(num_heads=num_heads, dtype=compute_dtype(cfg),
                                               name=name)

    def fn(query, key, value, mask=None, dtype=None):
        return attend(cfg, query, key, value, mask, self_attention, dtype)

    return nn.MultiHeadDotProductAttention(num_heads=num_heads, dtype=compute_dtype(cfg), name=name,
                                           attention_fn=fn)


def _projection_params(layer: nn.Module, width: int, dt) -> dict:
    """A Flax projection's parameters, created as Flax's (the call on one zero row that
    creates them is dead code once traced)."""
    layer(jp.zeros((1, width), dt))
    return layer.variables["params"]


def _query_and_kv_params(q, kv_width: int, num_heads: int, dt):
    """Inside a compact module: Flax's projected queries ``[B, M, h, e]`` and the key and
    value projections' parameters (``query`` / ``key`` / ``value``, as Flax's attention)."""
    d = q.shape[-1]
    dense = lambda name: nn.DenseGeneral((num_heads, d // num_heads), axis=-1, dtype=dt,  # noqa: E731
                                         name=name)
    return (dense("query")(q), _projection_params(dense("key"), kv_width, dt),
            _projection_params(dense("value"), kv_width, dt))


class LeanAttention(nn.Module):
    """Flax's multi-head attention with its parameters, each bias where it costs least
    (``cfg.attention_bias="outputs"``). Per head, with key and value kernels and biases
    ``W_k, b_k``, ``W_v, b_v`` and ``p = softmax(q (x W_k + b_k)^T)``:

        q . b_k is the same for every key, so the softmax drops it: p = softmax(q (x W_k)^T)
        p sums to one over the keys, so p (x W_v + b_v) = p (x W_v) + b_v

    The key bias is never added and the value bias is added to the ``M`` outputs instead
    of the ``N`` projected tokens: in the `small` RAM-PPO update that removes 16 passes over
    ``[4096, 91, 8, 32]`` per minibatch (the decoder's base and RAM key and value
    projections of the memory). The same function up to float rounding (every query row
    has at least one key: the memory always holds the current frame); the key bias gets no
    gradient, as it has none. ``inputs_q [B, M, d]``, ``inputs_kv [B, N, d]`` (None: the
    queries' own), ``mask [B, 1, M or 1, N]`` or None -> ``[B, M, d]``."""

    cfg: ModelConfig
    num_heads: int
    self_attention: bool = False

    @nn.compact
    def __call__(self, inputs_q, inputs_kv=None, mask=None):
        dt = compute_dtype(self.cfg)
        inputs_kv = inputs_q if inputs_kv is None else inputs_kv
        query, wk, wv = _query_and_kv_params(inputs_q, inputs_kv.shape[-1], self.num_heads, dt)
        x = inputs_kv.astype(dt)

        def project(w):   # Flax's DenseGeneral product, without its bias: [B, N, h, e]
            return jax.lax.dot_general(x, w["kernel"].astype(dt), (((x.ndim - 1,), (0,)), ((), ())))

        key, value = project(wk), project(wv)
        out = (attend(self.cfg, query, key, value, mask, self.self_attention, dt)
               + wv["bias"].astype(dt))                                    # [B, M, h, e]
        return nn.DenseGeneral(inputs_q.shape[-1], axis=(-2, -1), dtype=dt, name="out")(out)


class FoldedAttention(nn.Module):
    """Flax's multi-head attention with its parameters (``query`` / ``key`` / ``value`` /
    ``out``), the key and value projections folded into the queries and the output
    (``cfg.cross_attention="fold"``): with M queries and N > M memory tokens the memory is
    never projected. Per head h (key and value kernels ``W_k``, ``W_v`` ``[d, h, e]``):

        logits_h = (q_h W_k,h^T) memory^T / sqrt(e)       (q_h . b_k is the same for every
        out_h = (softmax(logits_h) memory) W_v,h + b_v     key: the softmax drops it; a row
                                                            of weights sums to one)

    The same maths as :func:`attention` (flax), other float rounding; 8.1 against 12.7 M
    multiply-adds per sample for ``small``'s decoder (M=16, N=91, d=256, 8 heads).
    ``q [B, M, d]``, ``memory [B, N, d]``, ``mask [B, 1, 1, N]`` or None -> ``[B, M, d]``."""

    cfg: ModelConfig
    num_heads: int

    @nn.compact
    def __call__(self, q, memory, mask=None):
        dt = compute_dtype(self.cfg)
        d, h = q.shape[-1], self.num_heads
        query, wk, wv = _query_and_kv_params(q, memory.shape[-1], h, dt)   # [B, M, h, e]
        mem = memory.astype(dt)
        query = query / jp.sqrt(d // h).astype(dt)
        qk = jp.einsum("bmhe,che->bhmc", query, wk["kernel"].astype(dt))   # [B, h, M, d]
        logits = jp.einsum("bhmc,bnc->bhmn", qk, mem)                      # [B, h, M, N]
        if mask is not None:
            logits = jp.where(mask, logits, jp.finfo(dt).min)
        w = jax.nn.softmax(logits).astype(dt)
        pm = jp.einsum("bhmn,bnc->bmhc", w, mem)                           # [B, M, h, d]
        x = (jp.einsum("bmhc,che->bmhe", pm, wv["kernel"].astype(dt))
             + wv["bias"].astype(dt))
        return nn.DenseGeneral(d, axis=(-2, -1), dtype=dt, name="out")(x)


class CrossAttention(nn.Module):
    """Queries ``[B, M, d]`` attend to ``memory [B, N, d]`` (key mask ``[B, N]``, or None:
    every key); folded (:class:`FoldedAttention`, same parameters) with
    ``cfg.cross_attention="fold"``, and with ``"fold_ram"`` in the RAM branches only
    (``ram=True``)."""

    cfg: ModelConfig
    ram: bool = False

    @nn.compact
    def __call__(self, q, memory, mask):
        m = None if mask is None else mask[:, None, None, :]
        form = self.cfg.cross_attention
        if form == "fold" or (form == "fold_ram" and self.ram):
            return FoldedAttention(self.cfg, self.cfg.heads, name="attn")(q, memory, m)
        return attention(self.cfg, self.cfg.heads, "attn")(q, memory, mask=m)


class ResidualCrossAttention(nn.Module):
    """RAM branch: ``Z_out(CrossAttention(Z_in(q); K, V))`` with zero-initialised gates."""

    cfg: ModelConfig

    @nn.compact
    def __call__(self, q, memory, mask):
        d = self.cfg.d_model
        zin = nn.Dense(d, kernel_init=nn.initializers.zeros, name="gate_in")(q)
        out = CrossAttention(self.cfg, ram=True, name="cross_attn")(zin, memory, mask)
        return nn.Dense(d, kernel_init=nn.initializers.zeros, name="gate_out")(out)


class EncoderLayer(nn.Module):
    cfg: ModelConfig

    @nn.compact
    def __call__(self, x, mask):
        c = self.cfg
        h = nn.LayerNorm(name="ln1")(x)
        # Flax: padded queries masked too (their rows come out uniform); the fused kernels:
        # keys only, since a fully masked row is undefined there. Padded tokens are never
        # attended to downstream, so the model's outputs are the same either way.
        m = (mask[:, None, None, :] if c.attention != "flax"
             else mask[:, None, :, None] & mask[:, None, None, :])
        h = attention(c, c.heads, "self_attn", self_attention=True)(h, h, mask=m)
        x = x + h
        ff = MLP((c.ff_mult * c.d_model, c.d_model), compute_dtype(c), name="ff")
        h = ff(nn.LayerNorm(name="ln2")(x))
        return x + h


class DecoderLayer(nn.Module):
    cfg: ModelConfig

    @nn.compact
    def __call__(self, q, memory, mask):
        c = self.cfg
        h = nn.LayerNorm(name="ln1")(q)
        q = q + attention(c, c.heads, "self_attn")(h, h)
        h = nn.LayerNorm(name="ln2")(q)
        cross = CrossAttention(c, name="cross_attn")(h, memory, mask)
        if c.ram:
            cross = cross + ResidualCrossAttention(c, name="ram")(h, memory, mask)
        q = q + cross
        ff = MLP((c.ff_mult * c.d_model, c.d_model), compute_dtype(c), name="ff")
        h = ff(nn.LayerNorm(name="ln3")(q))
        return q + h


class Heads(nn.Module):
    """Per-layer prediction heads on the anchor features ``[B, M, d]``."""

    cfg: ModelConfig

    @nn.compact
    def __call__(self, f, anchors):
        c = self.cfg
        logits = MLP((c.d_model, 1), name="score")(f)[..., 0]                     # [B, M]
        raw = MLP((c.d_model, c.horizon * 5), name="traj")(f)
        raw = raw.reshape(raw.shape[:-1] + (c.horizon, 5)).astype(jp.float32)
        # the anchor's straight line from the origin to its end point is the prior mean
        frac = (jp.arange(c.horizon) + 1.0) / c.horizon
        prior = anchors[None, :, None, :] * frac[None, None, :, None]             # [1, M, T, 2]
        mean = prior + raw[..., :2]
        log_std = jp.clip(raw[..., 2:4], c.min_log_std, c.max_log_std)
        rho = 0.99 * jp.tanh(raw[..., 4])
        scale = jax.nn.softplus(MLP((c.d_model, 1), name="velocity")(f)[..., 0]) + 1e-3
        return dict(logits=logits.astype(jp.float32), mean=mean, log_std=log_std, rho=rho,
                    scale=scale.astype(jp.float32))


def key_runs(cfg: ModelConfig, goal_mode: int) -> tuple[tuple[int, int], ...]:
    """The memory tokens that ``encode_features``' key mask keeps for a fixed ``goal_mode``
    (the same for every sample then), as ``(start, stop)`` runs over the N tokens: the past
    frames and patches, the goal point and goal image tokens where the mode uses them, no
    padding."""
    use_img = goal_mode in (GoalMode.IMAGE, GoalMode.BOTH)
    use_pt = goal_mode in (GoalMode.POINT, GoalMode.BOTH)
    n_obs = cfg.context + cfg.patch_grid**2
    keep = [True] * n_obs + [use_pt] + [use_img] * cfg.goal_grid**2
    keep += [False] * (-len(keep) % cfg.memory_multiple)
    runs, start = [], 0
    for kept, group in itertools.groupby(keep):
        stop = start + len(list(group))
        if kept:
            runs.append((start, stop))
        start = stop
    return tuple(runs)


def keep_keys(memory: jax.Array, runs: tuple[tuple[int, int], ...]) -> jax.Array:
    """``memory [B, N, d]`` -> the tokens of ``runs`` (``key_runs``) ``[B, N', d]``: with
    the masked keys gone the attention needs no mask (the same outputs)."""
    if runs == ((0, memory.shape[1]),):
        return memory
    return jp.concatenate([memory[:, a:b] for a, b in runs], 1)


class S2EPolicy(nn.Module):
    """``__call__(obs, anchors, goal_mode, train) -> dict`` of per-layer predictions.

    obs: ``frames [B, context+1, H, W, 3] uint8`` (oldest first, last = current),
    ``goal_point [B, 2]`` (robot frame / spacing), ``goal_image [B, H, W, 3] uint8``.
    anchors: ``[M, 2]`` intention points in the normalised shape space.
    goal_mode: ``[B]`` int: 0 neither, 1 image only, 2 point only, 3 both.
    Returns ``logits [L, B, M]``, ``mean/log_std [L, B, M, T, 2]``, ``rho [L, B, M, T]``,
    ``scale [L, B, M]`` and ``context [B, d]`` (pooled encoder output, for a value head).
    """

    cfg: ModelConfig

    def setup(self):
        c = self.cfg
        self.visual_encoder = visual_encoder(c)
        self.frame_proj = nn.Dense(c.d_model, name="frame_proj")
        self.patch_proj = nn.Dense(c.d_model, name="patch_proj")
        self.goal_img_proj = nn.Dense(c.d_model, name="goal_img_proj")
        self.goal_point_mlp = MLP((c.d_model, c.d_model), name="goal_point_mlp")
        self.anchor_mlp = MLP((c.d_model, c.d_model), name="anchor_mlp")
        n_tok = c.context + c.patch_grid**2 + 1 + c.goal_grid**2
        self.pos = self.param("pos_embed", nn.initializers.normal(0.02), (n_tok, c.d_model))
        self.mask_tokens = self.param("goal_mask_tokens", nn.initializers.normal(0.02),
                                      (2, c.d_model))
        self.enc = [EncoderLayer(c, name=f"encoder{i}") for i in range(c.encoder_layers)]
        self.enc_norm = nn.LayerNorm(name="encoder_norm")
        self.dec = [DecoderLayer(c, name=f"decoder{i}") for i in range(c.decoder_layers)]
        self.heads = [Heads(c, name=f"head{i}") for i in range(c.decoder_layers)]
        self.dec_norms = [nn.LayerNorm(name=f"decoder_norm{i}")
                          for i in range(c.decoder_layers)]

    def frame_features(self, images):
        """``[N, H, W, 3] uint8`` -> feature maps ``[N, h, w, C]`` float32, image by image."""
        return self.visual_encoder(images).astype(jp.float32)

    def encode(self, obs, goal_mode):
        """Tokens -> encoder memory ``[B, N, d]`` and key mask ``[B, N]`` (N: the tokens,
        padded with masked ones to a multiple of ``cfg.memory_multiple``)."""
        c = self.cfg
        frames = obs["frames"]
        b = frames.shape[0]
        seq = jp.concatenate([frames, obs["goal_image"][:, None]], 1)       # [B, k+2, H, W, 3]
        fmap = self.frame_features(seq.reshape((-1,) + seq.shape[2:]))
        fmap = fmap.reshape((b, c.context + 2) + fmap.shape[1:])
        return self.encode_features(fmap[:, : c.context].mean((2, 3)), fmap[:, c.context],
                                    fmap[:, c.context + 1], obs["goal_point"], goal_mode)

    def encode_features(self, past, current, goal_image, goal_point, goal_mode):
        """``encode`` from visual features: ``past [B, k, C]`` the past frames' pooled
        features (``frame_features(.).mean((1, 2))``, which a rollout can carry from step to
        step), ``current`` and ``goal_image`` feature maps ``[B, h, w, C]``."""
        c = self.cfg
        b = past.shape[0]
        past = self.frame_proj(past)                                        # [B, k, d]
        patches = self.patch_proj(grid_pool(current, c.patch_grid))
        goal_img = self.goal_img_proj(grid_pool(goal_image, c.goal_grid))
        goal_pt = self.goal_point_mlp(goal_point.astype(jp.float32))[:, None]
        use_img = (goal_mode == GoalMode.IMAGE) | (goal_mode == GoalMode.BOTH)
        use_pt = (goal_mode == GoalMode.POINT) | (goal_mode == GoalMode.BOTH)
        goal_pt = jp.where(use_pt[:, None, None], goal_pt, self.mask_tokens[0])
        goal_img = jp.where(use_img[:, None, None], goal_img, self.mask_tokens[1])
        x = jp.concatenate([past, patches, goal_pt, goal_img], 1) + self.pos
        n_obs = c.context + c.patch_grid**2
        mask = jp.concatenate([jp.ones((b, n_obs), bool), use_pt[:, None],
                               jp.repeat(use_img[:, None], c.goal_grid**2, 1)], 1)
        pad = -x.shape[1] % c.memory_multiple    # masked tokens to an aligned length
        if pad:
            x = jp.pad(x, ((0, 0), (0, pad), (0, 0)))
            mask = jp.pad(mask, ((0, 0), (0, pad)))
        x = x.astype(compute_dtype(c))
        for layer in self.enc:
            x = layer(x, mask)
        return self.enc_norm(x), mask

    def decode(self, memory, mask, anchors):
        b = memory.shape[0]
        q = jp.broadcast_to(self.anchor_mlp(anchors)[None], (b,) + (anchors.shape[0],
                                                                 self.cfg.d_model))
        # the queries' residual stream stays float32 when the memory comes in bf16 (the RL
        # rollout stores it so; every attention casts it to the compute dtype anyway)
        q = q.astype(jp.promote_types(memory.dtype, jp.float32))
        outs = []
        for layer, head, norm in zip(self.dec, self.heads, self.dec_norms, strict=True):
            q = layer(q, memory, mask)
            outs.append(head(norm(q), anchors))
        return {k: jp.stack([o[k] for o in outs]) for k in outs[0]}, q

    def __call__(self, obs, anchors, goal_mode, train: bool = False):
        memory, mask = self.encode(obs, goal_mode)
        out, _ = self.decode(memory, mask, anchors)
        m = mask.astype(jp.float32)[..., None]
        out["context"] = (memory.astype(jp.float32) * m).sum(1) / m.sum(1)
        return out


def sample_goal_mode(key: jax.Array, batch: int, probs) -> jax.Array:
    """Stochastic goal masking: ``probs [4]`` over ``GoalMode`` -> ``[batch]`` int."""
    return jax.random.choice(key, len(GoalMode), (batch,), p=jp.asarray(probs))
