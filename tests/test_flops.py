"""The jaxpr FLOP counter on hand-derived cases."""

import flax.linen as nn
import jax
import jax.numpy as jp

from s2e_jax import flops


def test_matmul_and_batched_einsum():
    assert flops.count(lambda x, w: x @ w, jp.zeros((8, 16)), jp.zeros((16, 32))) == 2 * 8 * 16 * 32
    f = lambda q, k: jp.einsum("bhqd,bhkd->bhqk", q, k)
    assert flops.count(f, jp.zeros((2, 4, 5, 8)), jp.zeros((2, 4, 7, 8))) == 2 * 2 * 4 * 5 * 7 * 8


def test_strided_conv():
    conv = nn.Conv(32, (3, 3), strides=2)
    x = jp.zeros((2, 16, 16, 3))
    p = conv.init(jax.random.PRNGKey(0), x)
    # output 2 x 8 x 8 x 32, each a 3 x 3 x 3 multiply-add
    assert flops.count(lambda v: conv.apply(p, v), x) == 2 * (2 * 8 * 8 * 32) * (3 * 3 * 3)


def test_scan_and_jit_multiplicity():
    w = jp.zeros((4, 4))
    g = jax.jit(lambda x: jax.lax.scan(lambda c, _: (c @ w, None), x, None, length=5)[0])
    assert flops.count(g, jp.zeros((4, 4))) == 5 * 2 * 4 * 4 * 4


def test_pallas_kernel_counts_once_per_grid_program():
    """Pallas' flash attention (the model's ``attention=pallas``): per (batch, head) program
    q k^T and p v over the padded keys, 2 x 2 x Q x K' x D each (K' = 128 for 91 keys)."""
    from s2e_jax.models.policy import pallas_attention

    b, q, h, d, k = 2, 16, 2, 16, 91
    n = flops.count(pallas_attention, jp.zeros((b, q, h, d)), jp.zeros((b, k, h, d)),
                    jp.zeros((b, k, h, d)))
    assert n == b * h * 2 * (2 * q * 128 * d)
