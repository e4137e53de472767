"""Photometric augmentation of BC batches: one random colour transform per sample.

The paper pretrains on real videos of many cities; our sim data come from a few train
palettes, and a CNN trained on them does not carry to the held-out palettes (RESULTS.md:
BC's mode weights peak in the train styles, flat in the held-out ones). The
transform here is the cheap stand-in for that variety: per sample, a hue rotation about the
grey axis, a saturation and a contrast change, per-channel gains and a brightness shift,
the same for the sample's history frames and its goal image (one scene, one camera).

    s2e pretrain --preset small color_jitter=0.3
"""

from __future__ import annotations

import jax
import jax.numpy as jp


def color_params(key: jax.Array, batch: int, strength: float) -> dict[str, jax.Array]:
    """Draw ``batch`` transforms at ``strength`` in [0, 1] -> dict of [B] / [B, 3] arrays.

    hue angle in [-pi s, pi s]; saturation, contrast in exp([-s, s]); channel gains in
    exp([-s/2, s/2]) each; brightness shift in [-s/4, s/4] (of the full range)."""
    ks = jax.random.split(key, 5)
    u = lambda k, lo, hi, shape=(batch,): jax.random.uniform(k, shape, minval=lo, maxval=hi)
    s = strength
    return dict(hue=u(ks[0], -jp.pi * s, jp.pi * s), saturation=jp.exp(u(ks[1], -s, s)),
                contrast=jp.exp(u(ks[2], -s, s)), gain=jp.exp(u(ks[3], -s / 2, s / 2,
                                                                 (batch, 3))),
                brightness=u(ks[4], -s / 4, s / 4))


def color_matrix(hue: jax.Array, saturation: jax.Array) -> jax.Array:
    """[B] angles and saturation factors -> [B, 3, 3]: a rotation by ``hue`` about the grey
    axis (1, 1, 1) / sqrt 3 (Rodrigues), then scaling of the part off that axis."""
    n = jp.full(3, 1.0 / jp.sqrt(3.0))
    grey = jp.outer(n, n)                                   # projection on the grey axis
    cross = jp.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    c, s = jp.cos(hue)[:, None, None], jp.sin(hue)[:, None, None]
    rot = grey + c * (jp.eye(3) - grey) + s * cross
    return grey + saturation[:, None, None] * (rot - grey)


def apply_color(images: jax.Array, params: dict[str, jax.Array]) -> jax.Array:
    """uint8 ``images [B, ..., H, W, 3]`` under each sample's transform -> uint8, same shape.

    Per sample: x in [0, 1]; x <- M x (hue, saturation); x <- m + contrast (x - m) with m the
    sample's mean grey level (over every image of the sample); x <- gain * x + brightness;
    clipped to [0, 1] and rounded."""
    b = images.shape[0]
    x = images.astype(jp.float32) / 255.0
    mat = color_matrix(params["hue"], params["saturation"])
    x = jp.einsum("bij,b...j->b...i", mat, x)
    bshape = (b,) + (1,) * (x.ndim - 1)
    mean = x.reshape(b, -1).mean(axis=1).reshape(bshape)
    x = mean + params["contrast"].reshape(bshape) * (x - mean)
    x = x * params["gain"].reshape((b,) + (1,) * (x.ndim - 2) + (3,))
    x = x + params["brightness"].reshape(bshape)
    return jp.round(jp.clip(x, 0.0, 1.0) * 255.0).astype(jp.uint8)


def augment_batch(key: jax.Array, batch: dict, strength: float) -> dict:
    """A BC batch with one colour transform per sample on its ``frames [B, C+1, H, W, 3]``
    and ``goal_image [B, H, W, 3]`` (together: one contrast pivot for both)."""
    b = batch["frames"].shape[0]
    p = color_params(key, b, strength)
    both = jp.concatenate([batch["frames"], batch["goal_image"][:, None]], axis=1)
    both = apply_color(both, p)
    return dict(batch, frames=both[:, :-1], goal_image=both[:, -1])
