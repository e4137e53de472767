"""PPO pieces on hand-derived numbers: GAE with truncation, the clipped objective, the
adaptive learning rate, RAM masking (frozen leaves bitwise unchanged)."""

from __future__ import annotations

import jax
import jax.numpy as jp
import numpy as np
import pytest

from s2e_jax import distributions as dist
from s2e_jax import ppo
from s2e_jax.models.config import named
from s2e_jax.models.rl import RLPolicy, from_pretrained, trainable_mask


def _gae_reference(r, v, boot, done, trunc, gamma, lam):
    """Straightforward per-environment loop, written from the GAE definition."""
    T, B = r.shape
    adv = np.zeros((T, B))
    for b in range(B):
        acc = 0.0
        for t in reversed(range(T)):
            nv = boot[b] if t == T - 1 else v[t + 1, b]
            if trunc[t, b]:
                delta = 0.0
            elif done[t, b]:
                delta = r[t, b] - v[t, b]
            else:
                delta = r[t, b] + gamma * nv - v[t, b]
            acc = delta + (0.0 if done[t, b] else gamma * lam * acc)
            adv[t, b] = acc
    return adv


def test_gae_hand_case():
    # one env, 3 steps, no episode end: A_2 = r2 + g*V3 - V2, A_1 = d1 + g*l*A_2, ...
    r = jp.array([[1.0], [0.0], [2.0]])
    v = jp.array([[0.5], [0.4], [0.3]])
    boot = jp.array([0.2])
    z = jp.zeros((3, 1))
    adv, ret = ppo.gae(r, v, boot, z, z, 0.9, 0.5)
    d2 = 2.0 + 0.9 * 0.2 - 0.3
    d1 = 0.0 + 0.9 * 0.3 - 0.4
    d0 = 1.0 + 0.9 * 0.4 - 0.5
    a2, a1 = d2, d1 + 0.45 * d2
    a0 = d0 + 0.45 * a1
    np.testing.assert_allclose(np.asarray(adv)[:, 0], [a0, a1, a2], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret), np.asarray(adv) + np.asarray(v), rtol=1e-6)


def test_gae_matches_reference_with_terminations_and_truncations():
    rng = np.random.default_rng(0)
    T, B = 12, 5
    r, v = rng.normal(size=(T, B)), rng.normal(size=(T, B))
    boot = rng.normal(size=B)
    done = rng.random((T, B)) < 0.2
    trunc = done & (rng.random((T, B)) < 0.5)
    adv, _ = ppo.gae(jp.asarray(r), jp.asarray(v), jp.asarray(boot), jp.asarray(done, float),
                     jp.asarray(trunc, float), 0.99, 0.95)
    np.testing.assert_allclose(np.asarray(adv), _gae_reference(r, v, boot, done, trunc,
                                                               0.99, 0.95), rtol=1e-5,
                               atol=1e-5)


def test_clipped_objective_and_kl():
    gmm = dist.GMM(logits=jp.zeros((4, 2)), mean=jp.zeros((4, 2, 1, 2)),
                   log_std=jp.zeros((4, 2, 1, 2)), rho=jp.zeros((4, 2, 1)))
    mode = jp.zeros(4, jp.int32)
    shape = jp.zeros((4, 1, 2))
    logp_new = ppo.joint_log_prob(gmm, mode, shape)
    # log q = log 1/2, log N(0; 0, I) = -log(2 pi)
    np.testing.assert_allclose(np.asarray(logp_new), np.log(0.5) - np.log(2 * np.pi),
                               rtol=1e-6)
    ratios = jp.array([0.5, 1.0, 1.5, 1.1])
    batch = ppo.Transition(memory=None, mask=None, mode=mode, shape=shape,
                           logp=logp_new - jp.log(ratios), value=jp.zeros(4),
                           reward=jp.zeros(4), done=jp.zeros(4), truncation=jp.zeros(4))
    adv = jp.array([1.0, -1.0, 1.0, -1.0])
    cfg = ppo.PPOConfig(value_coef=0.0, entropy_coef=0.0)
    loss, m = ppo.ppo_loss(gmm, jp.zeros(4), batch, adv, jp.zeros(4), cfg)
    a = (np.asarray(adv) - 0.0) / (np.asarray(adv).std() + 1e-8)
    rt = np.asarray(ratios)
    sur = np.minimum(rt * a, np.clip(rt, 0.8, 1.2) * a)
    assert float(loss) == pytest.approx(-sur.mean(), rel=1e-5)
    assert float(m["ppo/approx_kl"]) == pytest.approx(np.mean((rt - 1) - np.log(rt)), rel=1e-5)
    assert float(m["ppo/clip_frac"]) == pytest.approx(0.5)
    assert "ppo/approx_kl_mode" not in m
    # with log q stored: the log ratio split into mode (r_q) and shape (r / r_q) parts
    r_q = jp.array([0.8, 1.0, 2.0, 1.1])
    _, m2 = ppo.ppo_loss(gmm, jp.zeros(4), batch.replace(log_q=jp.log(0.5 / r_q)), adv,
                         jp.zeros(4), cfg)
    rq, rn = np.asarray(r_q), rt / np.asarray(r_q)
    assert float(m2["ppo/approx_kl_mode"]) == pytest.approx(np.mean((rq - 1) - np.log(rq)),
                                                            rel=1e-5)
    assert float(m2["ppo/approx_kl_shape"]) == pytest.approx(np.mean((rn - 1) - np.log(rn)),
                                                             rel=1e-5)
    assert float(m2["ppo/clip_frac_mode"]) == pytest.approx(0.25)   # only r_q = 2.0
    # the factored ablation: each factor's clipped surrogate, summed
    fac = ppo.PPOConfig(value_coef=0.0, entropy_coef=0.0, ratio="factored")
    loss_f, _ = ppo.ppo_loss(gmm, jp.zeros(4), batch.replace(log_q=jp.log(0.5 / r_q)), adv,
                             jp.zeros(4), fac)
    sur_f = sum(np.minimum(x * a, np.clip(x, 0.8, 1.2) * a) for x in (rq, rn))
    assert float(loss_f) == pytest.approx(-sur_f.mean(), rel=1e-5)
    with pytest.raises(ValueError, match="log q"):
        ppo.ppo_loss(gmm, jp.zeros(4), batch, adv, jp.zeros(4), fac)
    # parts=True (kl_budget=per_part): [rest, mode], the mode ratio's surrogate apart
    parts, _ = ppo.ppo_loss(gmm, jp.zeros(4), batch.replace(log_q=jp.log(0.5 / r_q)), adv,
                            jp.zeros(4), fac, parts=True)
    sur_q = np.minimum(rq * a, np.clip(rq, 0.8, 1.2) * a)
    np.testing.assert_allclose(np.asarray(parts), [-(sur_f - sur_q).mean(), -sur_q.mean()],
                               rtol=1e-5)
    with pytest.raises(ValueError, match="factored"):
        ppo.ppo_loss(gmm, jp.zeros(4), batch.replace(log_q=jp.log(0.5 / r_q)), adv,
                     jp.zeros(4), cfg, parts=True)


def test_factored_ratio_has_the_joint_gradient_at_the_old_policy():
    rng = np.random.default_rng(1)
    gmm = dist.GMM(logits=jp.asarray(rng.normal(size=(6, 3))),
                   mean=jp.asarray(rng.normal(size=(6, 3, 2, 2))),
                   log_std=jp.asarray(rng.normal(size=(6, 3, 2, 2)) * 0.3),
                   rho=jp.zeros((6, 3, 2)))
    mode = jp.asarray(rng.integers(0, 3, 6))
    shape = jp.asarray(rng.normal(size=(6, 2, 2)))
    batch = ppo.Transition(memory=None, mask=None, mode=mode, shape=shape,
                           logp=ppo.joint_log_prob(gmm, mode, shape), value=jp.zeros(6),
                           reward=jp.zeros(6), done=jp.zeros(6), truncation=jp.zeros(6),
                           log_q=ppo.mode_log_weight(gmm, mode))
    adv = jp.asarray(rng.normal(size=6))

    def grads(ratio):
        cfg = ppo.PPOConfig(value_coef=0.0, entropy_coef=0.0, ratio=ratio)
        return jax.grad(lambda g: ppo.ppo_loss(g, jp.zeros(6), batch, adv, jp.zeros(6),
                                               cfg)[0])(gmm)

    joint, factored = grads("joint"), grads("factored")
    for a, b in zip(jax.tree.leaves(joint), jax.tree.leaves(factored), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_adaptive_lr():
    c = ppo.PPOConfig(lr=1e-5, kl_target=0.01)
    assert float(ppo.adapt_lr(jp.asarray(1e-5), jp.asarray(0.05), c)) == pytest.approx(1e-5 / 1.5)
    assert float(ppo.adapt_lr(jp.asarray(1e-5), jp.asarray(0.001), c)) == pytest.approx(1.5e-5)
    assert float(ppo.adapt_lr(jp.asarray(1e-5), jp.asarray(0.01), c)) == pytest.approx(1e-5)
    assert float(ppo.adapt_lr(jp.asarray(1e-6), jp.asarray(1.0), c)) == pytest.approx(1e-6)


def test_per_part_step_and_schedules_by_hand():
    """kl_budget=per_part: Adam's first step is g / |g| per coordinate (bias-corrected
    moments), so each part moves every parameter by its own lr; the mode lr follows the
    mode KL around kl_target_mode and shrinks whenever the joint KL is above 2 kl_target."""
    c = ppo.PPOConfig(lr=1e-3, kl_target=0.01, kl_budget="per_part", ratio="factored",
                      kl_target_mode=0.002, weight_decay=0.0, lr_max=1.0)
    w = [jp.array([1.0, -2.0, 0.5])]
    opt, lr = ppo.init_optimizer(c, w)
    np.testing.assert_allclose(np.asarray(lr), [1e-3, 1e-3])
    lr = jp.array([1e-3, 4e-3])
    grads = [jp.array([[0.3, -0.1, 0.0], [-5.0, -7.0, 2.0]])]   # [rest, mode] of the leaf
    kl = {"ppo/approx_kl": jp.asarray(0.01), "ppo/approx_kl_mode": jp.asarray(0.0001)}
    (new,), _, lr2 = ppo.apply_update(w, grads, opt, lr, kl, c)
    np.testing.assert_allclose(np.asarray(new), [1.0 - 1e-3 + 4e-3, -2.0 + 1e-3 + 4e-3,
                                                 0.5 - 4e-3], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(lr2), [1e-3, 6e-3], rtol=1e-6)   # mode KL low: x1.5
    kl_hi = {"ppo/approx_kl": jp.asarray(0.03), "ppo/approx_kl_mode": jp.asarray(0.0001)}
    _, _, lr3 = ppo.apply_update(w, grads, opt, lr, kl_hi, c)
    np.testing.assert_allclose(np.asarray(lr3), [1e-3 / 1.5, 4e-3 / 1.5], rtol=1e-6)
    kl_mode_hi = {"ppo/approx_kl": jp.asarray(0.01), "ppo/approx_kl_mode": jp.asarray(0.005)}
    _, _, lr4 = ppo.apply_update(w, grads, opt, lr, kl_mode_hi, c)
    np.testing.assert_allclose(np.asarray(lr4), [1e-3, 4e-3 / 1.5], rtol=1e-6)


def _shared_toy(seed=0, modes=4, dim=200, sigma=0.05):
    """A GMM whose logits and means both read one shared vector ``w [dim]`` (as the RAM
    residual feeds both frozen heads), trajectories drawn at a small sigma, mode 0 favoured
    by the advantages. ``dim`` above the 40 mean coordinates leaves directions that move the
    logits without the means, as the real decoder's width does."""
    rng = np.random.default_rng(seed)
    A = jp.asarray(rng.normal(size=(modes, dim)))          # logits = A w
    B = jp.asarray(rng.normal(size=(modes, 5, 2, dim)))    # means = B w (5 waypoints)
    n = 256

    def gmm(w):
        return dist.GMM(logits=jp.broadcast_to(A @ w, (n, modes)),
                        mean=jp.broadcast_to(B @ w, (n, modes, 5, 2)),
                        log_std=jp.full((n, modes, 5, 2), np.log(sigma)),
                        rho=jp.zeros((n, modes, 5)))

    w0 = jp.zeros(dim)
    shape, mode = dist.sample(gmm(w0), jax.random.PRNGKey(seed))
    adv = jp.where(mode == 0, 1.0, -0.3) + 0.1 * jp.asarray(rng.normal(size=n))
    batch = ppo.Transition(memory=None, mask=None, mode=mode, shape=shape,
                           logp=ppo.joint_log_prob(gmm(w0), mode, shape), value=jp.zeros(n),
                           reward=jp.zeros(n), done=jp.zeros(n), truncation=jp.zeros(n),
                           log_q=ppo.mode_log_weight(gmm(w0), mode))
    return gmm, w0, batch, adv


@pytest.mark.parametrize("seed", [0, 1])
def test_per_part_budget_moves_the_mode_weights_the_joint_one_leaves(seed):
    """The mechanism of RESULTS.md on a toy: with the shape's 1/sigma gradient on shared
    parameters, 40 steps of the joint budget barely move the mode weights (mode KL ~1e-5);
    the per-part budget moves the favoured mode's weight 5x more (mode KL 20x). Its price,
    measured and not asserted: the joint KL ends 2-3x higher, as the mode's steps also move
    the means."""
    gmm, w0, batch, adv = _shared_toy(seed)
    n = adv.shape[0]

    def run(budget, ratio):
        c = ppo.PPOConfig(lr=1e-5, kl_budget=budget, ratio=ratio, entropy_coef=0.0,
                          value_coef=0.0, weight_decay=0.0)
        parts = budget == "per_part"

        def f(w):
            return ppo.ppo_loss(gmm(w[0]), jp.zeros(n), batch, adv, jp.zeros(n), c,
                                parts=parts)

        grad = jax.jit(jax.jacrev(f, has_aux=True) if parts else jax.grad(f, has_aux=True))
        w, (opt, lr) = [w0], ppo.init_optimizer(c, [w0])
        for _ in range(40):
            g, m = grad(w)
            w, opt, lr = ppo.apply_update(w, g, opt, lr, m, c)
        q = [jax.nn.softmax(gmm(x).logits[0])[0] for x in (w0, w[0])]
        return float(q[1] - q[0]), float(m["ppo/approx_kl_mode"])

    (dq_joint, kl_joint), (dq_part, kl_part) = run("joint", "joint"), run("per_part",
                                                                          "factored")
    assert dq_part > 0.005 and dq_part > 5 * abs(dq_joint), (dq_part, dq_joint)
    assert kl_part > 20 * kl_joint, (kl_part, kl_joint)


@pytest.fixture(scope="module")
def rl_setup():
    cfg = named("tiny")
    s = cfg.image_size
    obs = dict(frames=jp.zeros((2, cfg.context + 1, s, s, 3), jp.uint8),
               goal_point=jp.ones((2, 2)), goal_image=jp.zeros((2, s, s, 3), jp.uint8))
    anchors = jp.array([[4.0, 0.0], [3.0, 2.0], [3.0, -2.0], [1.0, 0.0]])
    rl = RLPolicy(cfg)
    params = rl.init(jax.random.PRNGKey(0), obs, jp.array([3, 3]), anchors)["params"]
    return cfg, rl, params, obs, anchors


def test_std_head_starts_at_sigma_one_and_ram_copy(rl_setup):
    cfg, rl, params, obs, anchors = rl_setup
    from s2e_jax.models.policy import S2EPolicy

    pre = S2EPolicy(cfg).init(jax.random.PRNGKey(7), obs, anchors, jp.array([3, 3]))["params"]
    merged = from_pretrained(params, pre)
    gmm, scale, value = rl.apply({"params": merged}, obs, jp.array([3, 3]), anchors)
    np.testing.assert_array_equal(np.asarray(gmm.log_std), 0.0)      # sigma = 1
    np.testing.assert_array_equal(np.asarray(gmm.rho), 0.0)
    out = S2EPolicy(cfg).apply({"params": pre}, obs, anchors, jp.array([3, 3]))
    np.testing.assert_array_equal(np.asarray(gmm.mean), np.asarray(out["mean"][-1]))
    np.testing.assert_array_equal(np.asarray(scale), np.asarray(out["scale"][-1]))
    ram = merged["base"]["decoder0"]["ram"]["cross_attn"]
    for a, b in zip(jax.tree.leaves(ram), jax.tree.leaves(pre["decoder0"]["cross_attn"]),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert value.shape == (2,)


def test_ram_masking_trains_only_ram_std_value(rl_setup):
    cfg, rl, params, obs, anchors = rl_setup
    mask = trainable_mask(params, "ram")
    flat = jax.tree_util.tree_flatten_with_path(mask)[0]
    trainable = {"/".join(str(getattr(k, "key", k)) for k in p) for p, f in flat if f}
    assert trainable and all(("ram" in t) or t.startswith(("std_head", "value"))
                             for t in trainable)
    assert not any("encoder" in t or "self_attn" in t for t in trainable)
    # one masked step on a non-zero loss: trainable leaves move, frozen ones keep their bits
    train, frozen, treedef = ppo.split(params, mask)
    grads = [jp.ones_like(x) for x in train]
    opt = ppo.optimizer(ppo.PPOConfig())
    upd, _ = opt.update(grads, opt.init(train), train)
    new = ppo.merge(ppo.adamw_step(train, upd, 1e-3, 0.01), frozen, mask, treedef)
    for (p, f), a, b in zip(flat, jax.tree.leaves(params), jax.tree.leaves(new), strict=True):
        if f:
            assert not np.array_equal(np.asarray(a), np.asarray(b)), p
        else:
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes(), p
    with pytest.raises(ValueError, match="finetune mode"):
        trainable_mask(params, "lora")


@pytest.mark.slow   # an env / export compile of its own: the full suite runs it
def test_rl_modes_base_takes_bc_mode_weights_and_rl_trajectories(rl_setup):
    """``eval rl_modes=base``: the mode logits of the frozen BC (the pretrained S2EPolicy run
    on its own), the mean trajectories and scales of the finetuned RAM policy."""
    cfg, rl, params, obs, anchors = rl_setup
    from s2e_jax.models import inference
    from s2e_jax.models.policy import S2EPolicy

    s = cfg.image_size
    k1, k2 = jax.random.split(jax.random.PRNGKey(3))
    obs = dict(frames=jax.random.randint(k1, (2, cfg.context + 1, s, s, 3), 0, 255, jp.uint8),
               goal_point=jp.array([[2.0, 1.0], [1.0, -2.0]]),
               goal_image=jax.random.randint(k2, (2, s, s, 3), 0, 255, jp.uint8))
    pre = S2EPolicy(cfg).init(jax.random.PRNGKey(7), obs, anchors, jp.array([3, 3]))["params"]
    merged = from_pretrained(params, pre)
    # a trained RAM: non-zero gates on every layer move logits and trajectories away from BC
    keys = iter(jax.random.split(jax.random.PRNGKey(11), 64))
    merged = jax.tree_util.tree_map_with_path(
        lambda p, x: x + 0.5 * jax.random.normal(next(keys), x.shape, x.dtype)
        if any("gate_" in str(getattr(k, "key", k)) for k in p) else x, merged)
    bc = S2EPolicy(cfg).apply({"params": pre}, inference.model_obs(obs, 1.0), anchors,
                              jp.array([3, 3]))
    kw = dict(kind="rl", spacing=1.0, goal="both")
    gmm_rl, scale_rl = inference.make_mixture(cfg, merged, anchors, **kw)(obs)
    gmm_b, scale_b = inference.make_mixture(cfg, merged, anchors, modes="base", **kw)(obs)
    assert np.abs(np.asarray(gmm_rl.logits - bc["logits"][-1])).max() > 1e-3   # RAM moved them
    assert np.abs(np.asarray(gmm_rl.mean - bc["mean"][-1])).max() > 1e-3
    np.testing.assert_allclose(gmm_b.logits, bc["logits"][-1], atol=1e-5)
    np.testing.assert_array_equal(gmm_b.mean, gmm_rl.mean)
    np.testing.assert_array_equal(scale_b, scale_rl)
    # the most likely waypoints: RL's mean of BC's argmax mode, times RL's scale of it
    m = np.argmax(np.asarray(bc["logits"][-1]), -1)
    want = np.asarray(gmm_rl.mean)[np.arange(2), m] * np.asarray(scale_rl)[np.arange(2), m,
                                                                           None, None]
    pol = inference.make_rl_policy(cfg, merged, anchors, spacing=1.0, modes="base")
    np.testing.assert_allclose(pol(obs, jax.random.PRNGKey(0)), want, rtol=1e-5, atol=1e-6)
    start, step = inference.make_cached_policy(cfg, merged, anchors, kind="rl", spacing=1.0,
                                               modes="base")         # closed-loop eval's path
    wp, _ = step(obs, start(obs), jax.random.PRNGKey(0))
    np.testing.assert_allclose(wp, want, rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="rl_modes"):
        inference.check_modes("bc", "base")
    with pytest.raises(ValueError, match="unknown value 'bcmodes'"):
        inference.check_modes("rl", "bcmodes")
