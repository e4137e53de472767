"""Anchor-guided Gaussian-mixture distribution over waypoint trajectories (S2E).

A trajectory ``w`` is ``T`` planar waypoints, ``w_t = (x_t, y_t)``. The policy head outputs ``M``
modes (one per anchor); mode ``m`` places an independent bivariate Gaussian on every waypoint::

    q(w) = sum_m q_m * prod_t N2(w_t; mu_{m,t}, Sigma_{m,t}),  q = softmax(logits)
    Sigma = [[sx^2, rho sx sy], [rho sx sy, sy^2]]

All functions are pure, jit/vmap friendly and accept arbitrary leading batch dims ``...`` (e.g.
``[B]`` or ``[T_roll, B]``). Correlations are clipped to ``|rho| <= 1 - 1e-6`` wherever they enter
a density or entropy, so ``rho = +-1`` stays finite.
"""

from __future__ import annotations

import math

import flax.struct
import jax
import jax.numpy as jnp
from jax.scipy.special import logsumexp

RHO_EPS = 1e-6
_LOG_2PI = math.log(2.0 * math.pi)


@flax.struct.dataclass
class GMM:
    """Mixture of ``M`` trajectory modes, each a product of ``T`` bivariate Gaussians.

    Attributes:
        logits: ``[..., M]`` unnormalised mode log-weights (``log q`` up to a constant).
        mean: ``[..., M, T, 2]`` waypoint means.
        log_std: ``[..., M, T, 2]`` ``(log sigma_x, log sigma_y)``.
        rho: ``[..., M, T]`` x/y correlation in ``(-1, 1)``.
    """

    logits: jax.Array
    mean: jax.Array
    log_std: jax.Array
    rho: jax.Array

    @property
    def num_modes(self) -> int:
        return self.mean.shape[-3]

    @property
    def horizon(self) -> int:
        return self.mean.shape[-2]

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.mean.shape[:-3]

    def log_weights(self) -> jax.Array:
        """``[..., M]`` normalised mode log-probabilities ``log q_m``."""
        return jax.nn.log_softmax(self.logits, axis=-1)


def _clip_rho(rho: jax.Array) -> jax.Array:
    return jnp.clip(rho, -1.0 + RHO_EPS, 1.0 - RHO_EPS)


def _log1m_rho2(rho: jax.Array) -> jax.Array:
    """``log(1 - rho^2)``; ``(1 - rho) * (1 + rho)`` avoids the cancellation of ``1 - rho * rho``
    near ``|rho| = 1``.

    Not ``log1p(-rho) + log1p(rho)``: jaxlib 0.10.2's CPU backend miscompiles a reduction fused
    with two ``log1p`` calls once the array has a few thousand elements (jit disagrees with eager by
    O(1)); tests/test_distributions.py checks jit against numpy at large batch sizes.
    """
    return jnp.log((1.0 - rho) * (1.0 + rho))


def bivariate_log_prob(
    x: jax.Array, mean: jax.Array, log_std: jax.Array, rho: jax.Array
) -> jax.Array:
    """Log density of a correlated bivariate normal.

    Args:
        x, mean, log_std: ``[..., 2]`` (broadcastable).
        rho: ``[...]`` correlation, clipped to ``|rho| <= 1 - 1e-6``.

    Returns:
        ``[...]`` ``log N2(x; mean, Sigma)``.
    """
    rho = _clip_rho(rho)
    u = (x - mean) * jnp.exp(-log_std)
    u1, u2 = u[..., 0], u[..., 1]
    log1m = _log1m_rho2(rho)
    # Whiten with the Cholesky factor L = [[1, 0], [rho, sqrt(1 - rho^2)]] of the correlation.
    v2 = (u2 - rho * u1) * jnp.exp(-0.5 * log1m)
    maha = u1 * u1 + v2 * v2
    return -_LOG_2PI - log_std[..., 0] - log_std[..., 1] - 0.5 * log1m - 0.5 * maha


def component_log_prob(gmm: GMM, x: jax.Array) -> jax.Array:
    """``[..., M]`` log-density ``sum_t log N2(x_t; mu_{m,t}, Sigma_{m,t})`` of ``x [..., T, 2]``
    under every mode."""
    lp = bivariate_log_prob(x[..., None, :, :], gmm.mean, gmm.log_std, gmm.rho)  # [..., M, T]
    return jnp.sum(lp, axis=-1)


def log_prob(gmm: GMM, x: jax.Array) -> jax.Array:
    """``[...]`` mixture log-density of trajectories ``x [..., T, 2]``."""
    return logsumexp(gmm.log_weights() + component_log_prob(gmm, x), axis=-1)


def select(gmm: GMM, mode: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Gather one mode per batch element.

    Args:
        mode: ``[...]`` integer mode index (broadcastable to the batch shape).

    Returns:
        ``(mean [..., T, 2], log_std [..., T, 2], rho [..., T])`` of the chosen mode.
    """
    mode = jnp.asarray(mode)
    idx3 = mode[..., None, None, None]
    mean = jnp.take_along_axis(gmm.mean, idx3, axis=-3)[..., 0, :, :]
    log_std = jnp.take_along_axis(gmm.log_std, idx3, axis=-3)[..., 0, :, :]
    rho = jnp.take_along_axis(gmm.rho, mode[..., None, None], axis=-2)[..., 0, :]
    return mean, log_std, rho


def mode_log_prob(gmm: GMM, x: jax.Array, mode: jax.Array) -> jax.Array:
    """``[...]`` ``log N_h(x)`` of ``x [..., T, 2]`` under the single mode ``h = mode [...]``
    (no mixture weight; the regression term of the AGDM loss)."""
    mean, log_std, rho = select(gmm, mode)
    return jnp.sum(bivariate_log_prob(x, mean, log_std, rho), axis=-1)


def sample(gmm: GMM, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Draw ``mode ~ Categorical(logits)``, then every waypoint ``~ N2`` independently.

    The waypoint draw is reparameterised (Cholesky form), so gradients flow into ``mean``,
    ``log_std`` and ``rho`` of the chosen mode.

    Returns:
        ``(x [..., T, 2], mode [...] int32)``.
    """
    k_mode, k_noise = jax.random.split(key)
    mode = jax.random.categorical(k_mode, gmm.logits, axis=-1)
    mean, log_std, rho = select(gmm, mode)
    z = jax.random.normal(k_noise, mean.shape, mean.dtype)
    z1, z2 = z[..., 0], z[..., 1]
    rho = _clip_rho(rho)
    std = jnp.exp(log_std)
    dx = std[..., 0] * z1
    dy = std[..., 1] * (rho * z1 + jnp.sqrt((1.0 - rho) * (1.0 + rho)) * z2)
    return mean + jnp.stack([dx, dy], axis=-1), mode


def sample_log_prob(gmm: GMM, key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """:func:`sample` plus the mixture log-density of the draw.

    Returns:
        ``(x [..., T, 2], mode [...], log_prob(gmm, x) [...])``.
    """
    x, mode = sample(gmm, key)
    return x, mode, log_prob(gmm, x)


def most_likely(gmm: GMM) -> jax.Array:
    """``[..., T, 2]`` mean trajectory of the highest-logit mode."""
    mean, _, _ = select(gmm, jnp.argmax(gmm.logits, axis=-1))
    return mean


def component_entropy(gmm: GMM) -> jax.Array:
    """``[..., M]`` exact entropy of each mode: ``sum_t 0.5 log((2 pi e)^2 |Sigma_{m,t}|)``."""
    rho = _clip_rho(gmm.rho)
    h = (_LOG_2PI + 1.0) + gmm.log_std[..., 0] + gmm.log_std[..., 1] + 0.5 * _log1m_rho2(rho)
    return jnp.sum(h, axis=-1)


def entropy(gmm: GMM) -> jax.Array:
    """``[...]`` the paper's mixture-entropy estimate
    ``sum_m q_m H(N_m) - sum_m q_m log q_m``, with ``|Sigma| = sx^2 sy^2 (1 - rho^2)``.

    Exact for ``M = 1``; for general ``M`` it is the standard upper bound on the true mixture
    entropy (tight when the modes do not overlap), which itself is ``>= sum_m q_m H(N_m)``.
    """
    log_q = gmm.log_weights()
    q = jnp.exp(log_q)
    # q log q with 0 log 0 = 0 (modes with -inf logits), finite gradients even when q underflows.
    q_log_q = q * jnp.where(q > 0, log_q, 0.0)
    return jnp.sum(q * component_entropy(gmm), axis=-1) - jnp.sum(q_log_q, axis=-1)
