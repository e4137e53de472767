"""Tests for s2e_jax.distributions against distrax references and hand-computed values."""

import math

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from s2e_jax import distributions as dist


def _cov(log_std, rho):
    """``[..., 2, 2]`` covariance built in numpy (float64) from ``log_std [..., 2]``, ``rho``."""
    s = np.exp(np.asarray(log_std, np.float64))
    rho = np.asarray(rho, np.float64)
    sx, sy = s[..., 0], s[..., 1]
    c = rho * sx * sy
    return np.stack([np.stack([sx**2, c], -1), np.stack([c, sy**2], -1)], -2)


def _f32(a):
    return jnp.asarray(a, jnp.float32)


def _random_gmm(seed, batch=(), m=3, t=4, rho_max=0.95):
    rng = np.random.default_rng(seed)
    return dist.GMM(
        logits=_f32(rng.normal(size=(*batch, m)) * 2.0),
        mean=_f32(rng.normal(size=(*batch, m, t, 2)) * 3.0),
        log_std=_f32(rng.uniform(-1.5, 1.0, size=(*batch, m, t, 2))),
        rho=_f32(rng.uniform(-rho_max, rho_max, size=(*batch, m, t))),
    )


def _reference_mixture(gmm):
    """distrax mixture: Categorical over M, components Independent(MVN [.., M, T] event 2) -> T."""
    s = jnp.exp(gmm.log_std)
    c = gmm.rho * s[..., 0] * s[..., 1]
    cov = jnp.stack([jnp.stack([s[..., 0] ** 2, c], -1), jnp.stack([c, s[..., 1] ** 2], -1)], -2)
    mvn = distrax.MultivariateNormalFullCovariance(gmm.mean, cov)
    comp = distrax.Independent(mvn, reinterpreted_batch_ndims=1)
    return distrax.MixtureSameFamily(distrax.Categorical(logits=gmm.logits), comp), comp


@jax.jit
def _reference_values(gmm, x):
    """distrax mixture log-prob of ``x [..., T, 2]``, per-component log-probs and entropies."""
    mix, comp = _reference_mixture(gmm)
    return mix.log_prob(x), comp.log_prob(x[..., None, :, :]), comp.entropy()


@jax.jit
def _reference_mvn_log_prob(x, mean, cov):
    return distrax.MultivariateNormalFullCovariance(mean, cov).log_prob(x)


# ---------------------------------------------------------------------------------------------
# Densities


def test_bivariate_standard_at_mean():
    lp = dist.bivariate_log_prob(jnp.array([1.5, -2.0]), jnp.array([1.5, -2.0]), jnp.zeros(2), 0.0)
    np.testing.assert_allclose(lp, -math.log(2 * math.pi), rtol=1e-6)
    # One unit away along x: -log(2 pi) - 1/2.
    lp = dist.bivariate_log_prob(jnp.array([1.0, 0.0]), jnp.zeros(2), jnp.zeros(2), 0.0)
    np.testing.assert_allclose(lp, -math.log(2 * math.pi) - 0.5, rtol=1e-6)


@pytest.mark.parametrize("rho_fixed", [None, 0.95, -0.95, 0.0])
def test_bivariate_matches_distrax(rho_fixed):
    rng, n = np.random.default_rng(0), 256
    x = _f32(rng.normal(size=(n, 2)) * 2.0)
    mean = _f32(rng.normal(size=(n, 2)))
    log_std = _f32(rng.uniform(-1.0, 1.0, size=(n, 2)))
    rho = _f32(rng.uniform(-0.95, 0.95, size=(n,)))
    if rho_fixed is not None:
        rho = jnp.full((n,), rho_fixed)
    ref = _reference_mvn_log_prob(x, mean, jnp.asarray(_cov(log_std, rho), jnp.float32))
    got = dist.bivariate_log_prob(x, mean, log_std, rho)
    assert got.shape == (n,)
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-3)


def test_bivariate_rho_at_limit_is_finite():
    x = jnp.array([[0.3, -0.2], [1.0, 1.0]])
    lp = dist.bivariate_log_prob(x, jnp.zeros(2), jnp.zeros(2), jnp.array([1.0, -1.0]))
    assert np.all(np.isfinite(lp))
    g = jax.grad(lambda r: dist.bivariate_log_prob(x[0], jnp.zeros(2), jnp.zeros(2), r))(0.999999)
    assert np.isfinite(g)


def test_log_prob_matches_distrax_mixture():
    gmm = _random_gmm(1, batch=(2, 5), m=3, t=4)
    x = gmm.mean[..., 1, :, :] + _f32(np.random.default_rng(2).normal(size=(2, 5, 4, 2)))
    ref_mix, ref_comp, _ = _reference_values(gmm, x)
    got = dist.log_prob(gmm, x)
    assert got.shape == (2, 5)
    np.testing.assert_allclose(got, ref_mix, rtol=1e-4, atol=1e-3)

    comp = dist.component_log_prob(gmm, x)
    assert comp.shape == (2, 5, 3)
    np.testing.assert_allclose(comp, ref_comp, rtol=1e-4, atol=1e-3)

    # mode_log_prob picks the chosen component of the reference (no mixture weight).
    mode = jnp.array([[0, 1, 2, 1, 0], [2, 2, 0, 1, 1]])
    want = np.take_along_axis(np.asarray(ref_comp), np.asarray(mode)[..., None], -1)
    np.testing.assert_allclose(dist.mode_log_prob(gmm, x, mode), want[..., 0], rtol=1e-4, atol=1e-3)


# ---------------------------------------------------------------------------------------------
# Entropy


def test_entropy_single_mode_rho0_exact():
    rng = np.random.default_rng(3)
    mean = _f32(rng.normal(size=(3, 1, 10, 2)))
    log_std = _f32(rng.uniform(-2.0, 1.0, size=(3, 1, 10, 2)))
    gmm = dist.GMM(jnp.zeros((3, 1)), mean, log_std, jnp.zeros((3, 1, 10)))
    ref = jax.jit(lambda m, s: distrax.Independent(distrax.Normal(m, s), 2).entropy())(
        mean[:, 0], jnp.exp(log_std[:, 0])
    )
    np.testing.assert_allclose(dist.entropy(gmm), ref, rtol=1e-5, atol=1e-4)


def test_entropy_single_mode_correlated_exact():
    gmm = _random_gmm(4, batch=(6,), m=1, t=5)
    _, _, ref_entropy = _reference_values(gmm, jnp.zeros((6, 5, 2)))
    np.testing.assert_allclose(dist.entropy(gmm), ref_entropy[:, 0], rtol=1e-4, atol=1e-3)


def test_entropy_two_mode_hand_formula():
    logits = np.array([0.3, -1.2])
    sx, sy, rho = np.array([0.5, 2.0]), np.array([1.5, 0.3]), np.array([0.4, -0.8])
    q = np.exp(logits) / np.exp(logits).sum()
    det = sx**2 * sy**2 * (1 - rho**2)
    h_comp = 0.5 * np.log((2 * np.pi * np.e) ** 2 * det)
    want = np.sum(q * h_comp) - np.sum(q * np.log(q))

    log_std = np.stack([np.log(sx), np.log(sy)], -1)[:, None, :]  # [M=2, T=1, 2]
    gmm = dist.GMM(
        jnp.asarray(logits, jnp.float32),
        jnp.zeros((2, 1, 2)),
        jnp.asarray(log_std, jnp.float32),
        jnp.asarray(rho[:, None], jnp.float32),
    )
    np.testing.assert_allclose(dist.entropy(gmm), want, rtol=1e-5)


def test_entropy_brackets_monte_carlo_mixture_entropy():
    """sum_m q_m H_m <= H(mixture) <= entropy(gmm); near equality for far-apart modes."""

    @jax.jit
    def mc_entropy(gmm, key):
        ref_mix, _ = _reference_mixture(gmm)
        return -jnp.mean(ref_mix.log_prob(ref_mix.sample(seed=key, sample_shape=(100_000,))))

    for spread, tight in [(0.5, False), (50.0, True)]:
        gmm = _random_gmm(5, m=3, t=1)
        gmm = gmm.replace(mean=gmm.mean * spread)
        h_mc = float(mc_entropy(gmm, jax.random.PRNGKey(7)))
        q = jax.nn.softmax(gmm.logits)
        lower = float(jnp.sum(q * dist.component_entropy(gmm)))
        upper = float(dist.entropy(gmm))
        assert lower - 0.02 <= h_mc <= upper + 0.02
        if tight:
            assert abs(h_mc - upper) < 0.02


def test_entropy_with_masked_mode():
    gmm = _random_gmm(8, m=3, t=2)
    masked = gmm.replace(logits=gmm.logits.at[2].set(-jnp.inf))
    two = jax.tree.map(lambda a: a[:2], gmm)
    np.testing.assert_allclose(dist.entropy(masked), dist.entropy(two), rtol=1e-6)
    g = jax.jit(jax.grad(lambda lg: dist.entropy(masked.replace(logits=lg))))(masked.logits)
    assert np.all(np.isfinite(g))


# ---------------------------------------------------------------------------------------------
# Sampling


def test_sampling_statistics():
    m, t, n = 3, 2, 200_000
    logits = jnp.log(jnp.array([0.5, 0.3, 0.2]))
    mean = jnp.array(
        [[[0.0, 1.0], [2.0, -1.0]], [[-3.0, 0.5], [1.0, 4.0]], [[5.0, 5.0], [-2.0, -2.0]]]
    )
    log_std = jnp.log(
        jnp.array([[[1.0, 0.5], [2.0, 1.0]], [[0.3, 0.3], [1.0, 3.0]], [[1.5, 0.7], [0.8, 0.8]]])
    )
    rho = jnp.array([[0.0, 0.9], [-0.7, 0.3], [0.95, -0.5]])
    gmm = dist.GMM(*(jnp.broadcast_to(a, (n, *a.shape)) for a in (logits, mean, log_std, rho)))

    x, mode, lp = jax.jit(dist.sample_log_prob)(gmm, jax.random.PRNGKey(9))
    assert x.shape == (n, t, 2) and mode.shape == (n,) and lp.shape == (n,)
    np.testing.assert_allclose(lp[:1000], dist.log_prob(gmm, x)[:1000], rtol=1e-6, atol=1e-5)

    x, mode = np.asarray(x, np.float64), np.asarray(mode)
    p = np.array([0.5, 0.3, 0.2])
    freq = np.bincount(mode, minlength=m) / n
    np.testing.assert_array_less(np.abs(freq - p), 3 * np.sqrt(p * (1 - p) / n))

    cov = _cov(log_std, rho)  # [M, T, 2, 2]
    for h in range(m):
        xh = x[mode == h]
        nh = len(xh)
        for w in range(t):
            std = np.sqrt(np.diag(cov[h, w]))
            emp_mean = xh[:, w].mean(0)
            np.testing.assert_array_less(np.abs(emp_mean - mean[h, w]), 5 * std / np.sqrt(nh))
            emp_cov = np.cov(xh[:, w].T)
            np.testing.assert_allclose(np.sqrt(np.diag(emp_cov)), std, rtol=0.02)
            emp_rho = emp_cov[0, 1] / np.sqrt(emp_cov[0, 0] * emp_cov[1, 1])
            assert abs(emp_rho - float(rho[h, w])) < 5 * (1 - float(rho[h, w]) ** 2) / np.sqrt(nh)
    # Waypoints are independent given the mode.
    xh = x[mode == 0]
    assert abs(np.corrcoef(xh[:, 0, 0], xh[:, 1, 0])[0, 1]) < 0.02


# ---------------------------------------------------------------------------------------------
# Gathering, shapes, jit


def test_most_likely_and_select():
    gmm = _random_gmm(10, batch=(4, 3), m=5, t=6)
    best = np.argmax(np.asarray(gmm.logits), -1)
    ml = dist.most_likely(gmm)
    assert ml.shape == (4, 3, 6, 2)
    mean_np = np.asarray(gmm.mean)
    i, j = np.meshgrid(np.arange(4), np.arange(3), indexing="ij")
    np.testing.assert_array_equal(ml, mean_np[i, j, best])

    mode = np.random.default_rng(11).integers(0, 5, size=(4, 3))
    mean, log_std, rho = dist.select(gmm, jnp.asarray(mode))
    assert mean.shape == (4, 3, 6, 2) and log_std.shape == (4, 3, 6, 2) and rho.shape == (4, 3, 6)
    np.testing.assert_array_equal(mean, mean_np[i, j, mode])
    np.testing.assert_array_equal(log_std, np.asarray(gmm.log_std)[i, j, mode])
    np.testing.assert_array_equal(rho, np.asarray(gmm.rho)[i, j, mode])


def test_shapes_and_jit_batch_4x3():
    gmm = _random_gmm(12, batch=(4, 3), m=5, t=10)
    x = _f32(np.random.default_rng(13).normal(size=(4, 3, 10, 2)))
    mode = jnp.zeros((4, 3), jnp.int32)
    key = jax.random.PRNGKey(14)
    eager = {
        "component": dist.component_log_prob(gmm, x),
        "log_prob": dist.log_prob(gmm, x),
        "mode": dist.mode_log_prob(gmm, x, mode),
        "entropy": dist.entropy(gmm),
        "most_likely": dist.most_likely(gmm),
        "sample": dist.sample(gmm, key),
    }
    jitted = jax.jit(
        lambda g, x, mode, key: {
            "component": dist.component_log_prob(g, x),
            "log_prob": dist.log_prob(g, x),
            "mode": dist.mode_log_prob(g, x, mode),
            "entropy": dist.entropy(g),
            "most_likely": dist.most_likely(g),
            "sample": dist.sample(g, key),
        }
    )(gmm, x, mode, key)
    shapes = {
        "component": (4, 3, 5),
        "log_prob": (4, 3),
        "mode": (4, 3),
        "entropy": (4, 3),
        "most_likely": (4, 3, 10, 2),
    }
    for name, shape in shapes.items():
        assert eager[name].shape == shape, name
    assert eager["sample"][0].shape == (4, 3, 10, 2) and eager["sample"][1].shape == (4, 3)
    for a, b in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    assert (gmm.num_modes, gmm.horizon, gmm.batch_shape) == (5, 10, (4, 3))


def _np_bivariate(x, mean, log_std, rho):
    """Textbook float64 density: quadratic form with ``(1 - rho^2)`` in the denominator."""
    s = np.exp(log_std)
    d = (x - mean) / s
    q = (d[..., 0] ** 2 - 2 * rho * d[..., 0] * d[..., 1] + d[..., 1] ** 2) / (1 - rho**2)
    return -np.log(2 * np.pi) - log_std.sum(-1) - 0.5 * np.log(1 - rho**2) - 0.5 * q


@pytest.mark.parametrize("n", [7, 4096, 40_000])
def test_jit_large_batch_matches_numpy(n):
    """jit at large batch agrees with a float64 numpy reference (jaxlib 0.10.2's CPU backend has
    size-dependent reduction miscompiles; an earlier log1p form of log(1 - rho^2) hit one)."""
    rng = np.random.default_rng(n)
    m, t = 3, 4
    lg, mean = rng.normal(size=(n, m)) * 2, rng.normal(size=(n, m, t, 2)) * 3
    ls, rho = rng.uniform(-1.5, 1, size=(n, m, t, 2)), rng.uniform(-0.95, 0.95, size=(n, m, t))
    x, mode = rng.normal(size=(n, t, 2)) * 3, rng.integers(0, m, size=n)
    gmm = dist.GMM(*(jnp.asarray(a, jnp.float32) for a in (lg, mean, ls, rho)))

    comp = _np_bivariate(x[:, None], mean, ls, rho).sum(-1)
    log_q = lg - np.log(np.exp(lg).sum(-1, keepdims=True))
    top = (log_q + comp).max(-1, keepdims=True)
    h_comp = (np.log(2 * np.pi) + 1 + ls.sum(-1) + 0.5 * np.log(1 - rho**2)).sum(-1)
    want = {
        "comp": comp,
        "lp": np.log(np.exp(log_q + comp - top).sum(-1)) + top[..., 0],
        "mode": comp[np.arange(n), mode],
        "ent": (np.exp(log_q) * (h_comp - log_q)).sum(-1),
    }
    got = jax.jit(
        lambda g, x, mode: {
            "comp": dist.component_log_prob(g, x),
            "lp": dist.log_prob(g, x),
            "mode": dist.mode_log_prob(g, x, mode),
            "ent": dist.entropy(g),
        }
    )(gmm, jnp.asarray(x, jnp.float32), jnp.asarray(mode))
    for k, v in want.items():
        np.testing.assert_allclose(np.asarray(got[k], np.float64), v, rtol=1e-4, atol=1e-3)


def test_vmap_and_grad():
    gmm = _random_gmm(15, batch=(7,), m=3, t=4)
    x = _f32(np.random.default_rng(16).normal(size=(7, 4, 2)))
    v = jax.jit(jax.vmap(dist.log_prob))(gmm, x)
    np.testing.assert_allclose(v, dist.log_prob(gmm, x), rtol=1e-6)
    loss = lambda g: jnp.sum(dist.log_prob(g, x) + dist.entropy(g))
    grads = jax.jit(jax.grad(loss))(gmm)
    assert all(np.all(np.isfinite(a)) for a in jax.tree.leaves(grads))


# ---------------------------------------------------------------------------------------------
# Property: finite log-densities

_M, _T = 3, 4
_log_prob_jit = jax.jit(dist.log_prob)


def _arr(shape, lo, hi):
    lo, hi = float(np.float32(lo)), float(np.float32(hi))
    return hnp.arrays(np.float32, shape, elements=st.floats(lo, hi, width=32, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(
    logits=_arr((_M,), -30.0, 30.0),
    mean=_arr((_M, _T, 2), -100.0, 100.0),
    log_std=_arr((_M, _T, 2), -5.0, 3.0),
    rho=_arr((_M, _T), -0.999, 0.999),
    x=_arr((_T, 2), -100.0, 100.0),
)
def test_log_prob_finite(logits, mean, log_std, rho, x):
    gmm = dist.GMM(*(jnp.asarray(a) for a in (logits, mean, log_std, rho)))
    lp = _log_prob_jit(gmm, jnp.asarray(x))
    assert np.isfinite(lp)
