"""The anchor-GMM policy at the tiny size: head shapes, goal masking, mode assignment, the AGDM
loss on a hand-computed case, RAM at init, inference, mAP on hand-made predictions."""

from __future__ import annotations

import dataclasses

import jax
import jax.extend
import jax.numpy as jp
import numpy as np
import pytest

from s2e_jax import losses
from s2e_jax.config import ConfigError
from s2e_jax.models import inference
from s2e_jax.models.config import check, named
from s2e_jax.models.policy import S2EPolicy, sample_goal_mode

CFG = named("tiny")


def _obs(b=3, seed=0):
    rng = np.random.default_rng(seed)
    s = CFG.image_size
    return dict(frames=jp.asarray(rng.integers(0, 255, (b, CFG.context + 1, s, s, 3)), jp.uint8),
                goal_point=jp.asarray(rng.normal(size=(b, 2)), jp.float32),
                goal_image=jp.asarray(rng.integers(0, 255, (b, s, s, 3)), jp.uint8))


ANCHORS = jp.array([[4.0, 0.0], [3.0, 2.0], [3.0, -2.0], [1.0, 0.0]])


@pytest.fixture(scope="module")
def model_params():
    model = S2EPolicy(CFG)
    params = jax.jit(model.init)(jax.random.PRNGKey(0), _obs(), ANCHORS, jp.array([0, 1, 3]))
    return model, params


def test_head_shapes(model_params):
    model, params = model_params
    out = jax.jit(model.apply)(params, _obs(), ANCHORS, jp.array([0, 2, 3]))
    L, B, M, T = CFG.decoder_layers, 3, CFG.num_anchors, CFG.horizon
    assert out["logits"].shape == (L, B, M)
    assert out["mean"].shape == out["log_std"].shape == (L, B, M, T, 2)
    assert out["rho"].shape == (L, B, M, T) and out["scale"].shape == (L, B, M)
    assert out["context"].shape == (B, CFG.d_model)
    assert (np.abs(np.asarray(out["rho"])) < 1).all() and (np.asarray(out["scale"]) > 0).all()
    # masked goals do not leak: changing the goal point changes nothing when it is masked
    o2 = dict(_obs(), goal_point=_obs()["goal_point"] + 10.0)
    a = jax.jit(model.apply)(params, _obs(), ANCHORS, jp.array([0, 1, 2]))
    b = jax.jit(model.apply)(params, o2, ANCHORS, jp.array([0, 1, 2]))
    np.testing.assert_allclose(a["mean"][:, :2], b["mean"][:, :2], atol=1e-5)
    assert not np.allclose(a["mean"][:, 2], b["mean"][:, 2], atol=1e-4)


def test_goal_masking_frequencies():
    modes = np.asarray(sample_goal_mode(jax.random.PRNGKey(1), 200_000, CFG.goal_mask_probs))
    freq = np.bincount(modes, minlength=4) / len(modes)
    np.testing.assert_allclose(freq, [0.35, 0.20, 0.40, 0.05], atol=0.005)


def test_assigned_mode_is_nearest_anchor_end_point():
    t = np.linspace(0.25, 1.0, CFG.horizon)[:, None]
    gts = jp.asarray(np.stack([t * [3.1, 1.8], t * [0.9, 0.2], t * [3.9, 0.1], t * [2.8, -2.5]]))
    h = losses.assign_modes(ANCHORS, losses.target_shape(gts, jp.ones(4)))
    assert np.asarray(h).tolist() == [1, 3, 0, 2]


def test_agdm_loss_hand_computed():
    """One layer, 2 modes, T=1: NLL of the assigned mode + its -log q + (v_h - v)^2."""
    anchors = jp.array([[2.0, 0.0], [0.0, 2.0]])
    out = dict(logits=jp.array([[[0.0, np.log(3.0)]]]),              # q = (1/4, 3/4)
               mean=jp.array([[[[[1.0, 0.0]], [[0.0, 1.0]]]]]),
               log_std=jp.zeros((1, 1, 2, 1, 2)), rho=jp.zeros((1, 1, 2, 1)),
               scale=jp.array([[[0.5, 2.0]]]))
    batch = dict(waypoints=jp.array([[[0.0, 3.0]]]), velocity_scale=jp.array([1.5]))
    loss, m = losses.agdm_loss(out, batch, anchors)
    # shape = (0, 2) -> nearest anchor is mode 1; residual (0, 1), unit variances
    nll = np.log(2 * np.pi) + 0.5 * (0.0**2 + 1.0**2)
    cls = -np.log(0.75)
    reg = (2.0 - 1.5) ** 2
    assert float(m["loss/nll"]) == pytest.approx(nll, rel=1e-5)
    assert float(m["loss/cls"]) == pytest.approx(cls, rel=1e-5)
    assert float(loss) == pytest.approx(nll + cls + reg, rel=1e-5)
    # the discrete variant drops the NLL
    loss_d, _ = losses.agdm_loss(out, batch, anchors, "discrete")
    assert float(loss_d) == pytest.approx(cls + reg, rel=1e-5)
    # cls_weight scales the cross-entropy alone; the reported parts stay unweighted
    loss_w, m_w = losses.agdm_loss(out, batch, anchors, cls_weight=4.0)
    assert float(loss_w) == pytest.approx(nll + 4.0 * cls + reg, rel=1e-5)
    assert float(m_w["loss/cls"]) == pytest.approx(cls, rel=1e-5)


def test_ram_at_init_equals_pretrained(model_params):
    model, params = model_params
    ram_cfg = dataclasses.replace(CFG, ram=True)
    ram_model = S2EPolicy(ram_cfg)
    ram_params = ram_model.init(jax.random.PRNGKey(5), _obs(), ANCHORS, jp.array([3, 3, 3]))
    # pretrained weights in, new branch (zero gates) beside them
    merged = jax.tree_util.tree_map(lambda x: x, ram_params)
    p = dict(merged["params"])
    for k, v in params["params"].items():
        if k.startswith("decoder"):
            p[k] = dict(p[k], **v)
        else:
            p[k] = v
    a = model.apply(params, _obs(), ANCHORS, jp.array([0, 2, 3]))
    b = ram_model.apply({"params": p}, _obs(), ANCHORS, jp.array([0, 2, 3]))
    for k in ("logits", "mean", "log_std", "rho", "scale"):
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]))


def test_inference_policy_metric_waypoints(model_params):
    _, params = model_params
    policy = jax.jit(inference.make_policy(CFG, params["params"], ANCHORS, spacing=0.5))
    obs = dict(_obs(), goal_point=_obs()["goal_point"] * 0.5)       # metres
    wp = policy(obs, jax.random.PRNGKey(0))
    assert wp.shape == (3, CFG.horizon, 2) and np.isfinite(np.asarray(wp)).all()
    sampled = inference.make_policy(CFG, params["params"], ANCHORS, sample=True)
    assert sampled(obs, jax.random.PRNGKey(1)).shape == (3, CFG.horizon, 2)
    with pytest.raises(ValueError, match="goal"):
        inference.make_policy(CFG, params["params"], ANCHORS, goal="gps")


def test_map_hand_made():
    gt = np.zeros((2, 1, 2))
    gt[:, 0] = [[1.0, 0.0], [0.0, 1.0]]
    traj = np.zeros((2, 2, 1, 2))
    traj[0, 0, 0], traj[0, 1, 0] = [1.1, 0.0], [5.0, 5.0]          # sample 0: best mode hits
    traj[1, 0, 0], traj[1, 1, 0] = [4.0, 4.0], [0.0, 1.2]          # sample 1: 2nd mode hits
    probs = np.array([[0.9, 0.1], [0.6, 0.4]])
    # threshold 0.5: detections by score 0.9 TP, 0.6 FP, 0.4 TP, 0.1 FP -> AP = 1*0.5 + 2/3*0.5
    ap = losses.mean_average_precision(traj, probs, gt, thresholds=(0.5,))
    assert ap == pytest.approx(0.5 + (2 / 3) * 0.5)
    ade, fde = losses.min_ade_fde(jp.asarray(traj), jp.asarray(probs), jp.asarray(gt))
    np.testing.assert_allclose(np.asarray(ade), [0.1, 0.2], atol=1e-6)


def test_mode_scores_hand_made():
    """Anchors at (4, 0) and (0, 4); ground-truth end points (2, 0) / 2 = (1, 0) -> anchor 0,
    and (0, 3) / 1 -> anchor 1 (the scale divides the waypoints first)."""
    anchors = np.array([[4.0, 0.0], [0.0, 4.0]])
    gt = np.array([[[2.0, 0.0]], [[0.0, 3.0]]])
    probs = np.array([[0.7, 0.3], [0.6, 0.4]])
    m = losses.mode_scores(probs, anchors, gt, np.array([2.0, 1.0]))
    assert m["mode_acc"] == pytest.approx(0.5)
    assert m["p_assigned"] == pytest.approx((0.7 + 0.4) / 2)
    assert m["p_max"] == pytest.approx((0.7 + 0.6) / 2)


def test_config_checks():
    with pytest.raises(ConfigError, match="patch_grid"):
        check(dataclasses.replace(CFG, patch_grid=3))
    with pytest.raises(ConfigError, match="num_anchors=1"):
        check(dataclasses.replace(CFG, variant="single"))
    with pytest.raises(ConfigError, match="goal_mask_probs"):
        check(dataclasses.replace(CFG, goal_mask_probs=(0.5, 0.5, 0.5, 0.0)))
    with pytest.raises(ValueError, match="known"):
        named("huge")


def test_fused_attention_kernel_matches_flax(model_params):
    """``model.attention=xla`` (``jax.nn.dot_product_attention``, the cuDNN kernel's
    interface) gives Flax's attention outputs with the same parameters, every goal mode
    (masked goal tokens) included; cudnn without bf16 is refused."""
    model, params = model_params
    modes = jp.array([0, 1, 2])
    a = jax.jit(model.apply)(params, _obs(), ANCHORS, modes)
    a3 = jax.jit(model.apply)(params, _obs(), ANCHORS, jp.array([3, 3, 3]))
    # pallas: the encoder's masked self-attention (83 tokens) through the Pallas kernel;
    # pallas_block: every attention (the decoder's 4 queries, masked goal tokens) through ours
    for kernel in ("xla", "pallas", "pallas_block"):
        fused = S2EPolicy(dataclasses.replace(CFG, attention=kernel))
        b = jax.jit(fused.apply)(params, _obs(), ANCHORS, modes)
        for k in ("logits", "mean", "log_std", "rho", "scale", "context"):
            np.testing.assert_allclose(np.asarray(a[k]), np.asarray(b[k]), rtol=1e-5,
                                       atol=1e-5, err_msg=f"{kernel} {k}")
        b3 = jax.jit(fused.apply)(params, _obs(), ANCHORS, jp.array([3, 3, 3]))
        np.testing.assert_allclose(np.asarray(a3["mean"]), np.asarray(b3["mean"]), atol=1e-5)
    with pytest.raises(ConfigError, match="bfloat16"):
        check(dataclasses.replace(CFG, attention="cudnn"))
    with pytest.raises(ConfigError, match="flax, xla, cudnn, pallas"):
        check(dataclasses.replace(CFG, attention="flash"))


def _plain_sum(q, k, v, mask):
    return (jax.nn.dot_product_attention(q, k, v, mask=mask, implementation="xla") ** 2).sum()


def _even_sum(q, k, v, mask):
    from s2e_jax.models.policy import even_masked_attention

    return (even_masked_attention(q, k, v, mask, "xla") ** 2).sum()


def test_fused_attention_pads_odd_lengths_and_keeps_the_real_rows():
    """cuDNN takes a mask only at even sequence lengths: ``even_masked_attention`` (the
    cudnn path) pads Q and K / V by one (padded keys masked, padded query rows dropped).
    Run with XLA's kernel here: odd Q = 3 / K = 5 and even 4 / 6 with a key mask give the
    unpadded kernel's outputs and input gradients; and the xla module (the mask passed as
    it is) gives Flax's."""
    from s2e_jax.models.policy import attention

    rng = np.random.default_rng(0)
    cfg_x = dataclasses.replace(CFG, attention="xla")
    h, dh = CFG.heads, CFG.d_model // CFG.heads
    for q_len, k_len in ((3, 5), (4, 6)):
        keep = jp.asarray(rng.random((2, k_len)) < 0.6).at[:, 0].set(True)
        mask = keep[:, None, None, :]
        qh = jp.asarray(rng.normal(size=(2, q_len, h, dh)), jp.float32)
        kh = jp.asarray(rng.normal(size=(2, k_len, h, dh)), jp.float32)
        vh = jp.asarray(rng.normal(size=(2, k_len, h, dh)), jp.float32)
        np.testing.assert_allclose(np.asarray(_plain_sum(qh, kh, vh, mask)),
                                   np.asarray(_even_sum(qh, kh, vh, mask)), rtol=1e-5)
        ga = jax.grad(_plain_sum, argnums=(0, 1, 2))(qh, kh, vh, mask)
        gb = jax.grad(_even_sum, argnums=(0, 1, 2))(qh, kh, vh, mask)
        for a, b in zip(ga, gb, strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-5)

        q = jp.asarray(rng.normal(size=(2, q_len, CFG.d_model)), jp.float32)
        kv = jp.asarray(rng.normal(size=(2, k_len, CFG.d_model)), jp.float32)
        ref = attention(CFG, CFG.heads, "a")
        params = ref.init(jax.random.PRNGKey(1), q, kv, mask=mask)
        fused = attention(cfg_x, CFG.heads, "a")
        a = ref.apply(params, q, kv, mask=mask)
        b = fused.apply(params, q, kv, mask=mask)
        assert b.shape == (2, q_len, CFG.d_model)
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5)
        ga = jax.grad(_total, argnums=2)(ref, params, q, kv, mask)
        gb = jax.grad(_total, argnums=2)(fused, params, q, kv, mask)
        np.testing.assert_allclose(np.asarray(ga), np.asarray(gb), rtol=1e-4, atol=1e-5)


def _total(module, params, q, kv, mask):
    return module.apply(params, q, kv, mask=mask).sum()


def _attention_case(rng, cfg, q_len, k_len, masked, self_attention=False):
    """Inputs ``q [2, Q, d]``, ``kv [2, K, d]`` (``kv = q`` for a self-attention), a key
    mask ``[2, 1, 1, K]`` or None, and Flax's attention with its parameters, every one
    shifted off its initial value (non-zero biases, so that their gradients count too)."""
    q = jp.asarray(rng.normal(size=(2, q_len, CFG.d_model)), jp.float32)
    kv = q if self_attention else jp.asarray(rng.normal(size=(2, k_len, CFG.d_model)),
                                             jp.float32)
    mask = None
    if masked:
        mask = jp.asarray(rng.random((2, k_len)) < 0.6).at[:, 0].set(True)[:, None, None, :]
    ref = _flax_attention(cfg)
    params = ref.init(jax.random.PRNGKey(1), q, kv, mask=mask)
    params = jax.tree.map(lambda x: x + 0.1 * jp.asarray(rng.normal(size=x.shape), x.dtype),
                          params)
    return q, kv, mask, ref, params


def _flax_attention(cfg):
    from s2e_jax.models.policy import attention

    return attention(cfg, CFG.heads, "a")


def _assert_matches_flax(ref, params, q, kv, mask, b, gb, dtype, tol):
    """The fused kernel's outputs ``b`` and gradients ``gb`` (parameters, keys / values)
    against Flax's: per leaf in float32; in bf16 against the largest gradient (the key
    bias's true gradient is zero, a softmax ignores a shift: bf16 leaves it rounding)."""
    a = ref.apply(params, q, kv, mask=mask)
    ga = jax.grad(_total, argnums=(1, 2))(ref, params, q, kv, mask)
    assert b.shape == a.shape == q.shape
    np.testing.assert_allclose(np.asarray(a, np.float32), np.asarray(b, np.float32),
                               rtol=tol, atol=tol)
    top = max(float(np.abs(np.asarray(x, np.float32)).max()) for x in jax.tree.leaves(ga))
    for x, y in zip(jax.tree.leaves(ga), jax.tree.leaves(gb), strict=True):
        own = float(np.abs(np.asarray(x, np.float32)).max())
        scale = max(1.0, own if dtype == "float32" else top)
        np.testing.assert_allclose(np.asarray(x, np.float32) / scale,
                                   np.asarray(y, np.float32) / scale, atol=tol)


def test_pallas_attention_matches_flax():
    """``model.attention=pallas`` (Pallas' fused flash kernel; its interpreter on the CPU):
    Flax's outputs and gradients (inputs, every parameter) with the same parameters, for 16
    queries against 16 keys (no padding) and 91 keys (padded to 128, the pads masked by
    segment ids), in float32 and bf16; a key mask, or 4 queries (Triton's tiles start at
    16), take XLA's kernel, with the same outputs."""
    from s2e_jax.models import policy
    from s2e_jax.models.policy import attention, pallas_supports

    assert pallas_supports(16, 91, 16) and pallas_supports(16, 16, 32)
    assert not pallas_supports(4, 91, 16) and not pallas_supports(16, 8, 16)
    assert not pallas_supports(16, 91, 24) and not pallas_supports(256, 256, 16)
    rng = np.random.default_rng(0)
    calls = []
    real = policy.pallas_attention
    def spy(q, k, v):
        calls.append(k.shape[1])
        return real(q, k, v)

    for dtype, tol in (("float32", 2e-5), ("bfloat16", 3e-2)):
        cfg = dataclasses.replace(CFG, dtype=dtype)
        cfg_p = dataclasses.replace(cfg, attention="pallas")
        for q_len, k_len, masked in ((16, 16, False), (16, 91, False), (16, 91, True),
                                     (4, 91, False)):
            q, kv, mask, ref, params = _attention_case(rng, cfg, q_len, k_len, masked)
            fused = attention(cfg_p, CFG.heads, "a")
            n0 = len(calls)
            policy.pallas_attention = spy
            try:
                b = fused.apply(params, q, kv, mask=mask)
                gb = jax.grad(_total, argnums=(1, 2))(fused, params, q, kv, mask)
            finally:
                policy.pallas_attention = real
            # the kernel runs exactly where it should: unmasked, 16 queries
            assert (len(calls) > n0) == (q_len == 16 and not masked), (q_len, k_len, masked)
            _assert_matches_flax(ref, params, q, kv, mask, b, gb, dtype, tol)


def _kept(module, params, x, mask):
    """Self-attention's sum over the kept rows (a masked row is read by no layer)."""
    out = module.apply(params, x, x, mask=mask[:, None, None, :])
    return (out * mask[..., None]).sum()


def test_pallas_self_attention_with_a_key_mask_matches_flax():
    """``model.attention=pallas`` in a self-attention with a key mask (the encoder's): the
    mask through the kernel's segment ids, 91 tokens padded to 128 (and 16, none): the kept
    rows' outputs and every gradient those rows give are Flax's with the same key mask,
    in float32; the encoder layer takes that path."""
    from s2e_jax.models import policy
    from s2e_jax.models.policy import attention

    assert policy.pallas_supports(91, 91, 16, self_attention=True)
    assert not policy.pallas_supports(200, 200, 16, self_attention=True)
    assert not policy.pallas_supports(16, 91, 16, self_attention=True)
    rng = np.random.default_rng(1)
    cfg_p = dataclasses.replace(CFG, attention="pallas")
    for n in (91, 16):
        x = jp.asarray(rng.normal(size=(2, n, CFG.d_model)), jp.float32)
        mask = jp.asarray(rng.random((2, n)) < 0.7).at[:, 0].set(True)
        ref = attention(CFG, CFG.heads, "a")
        params = ref.init(jax.random.PRNGKey(2), x, x, mask=mask[:, None, None, :])
        params = jax.tree.map(lambda p: p + 0.1 * jp.asarray(rng.normal(size=p.shape),
                                                              p.dtype), params)
        fused = attention(cfg_p, CFG.heads, "a", self_attention=True)
        a = ref.apply(params, x, x, mask=mask[:, None, None, :])
        b = fused.apply(params, x, x, mask=mask[:, None, None, :])
        keep = np.asarray(mask)
        np.testing.assert_allclose(np.asarray(a)[keep], np.asarray(b)[keep], atol=2e-5)
        ga = jax.grad(_kept, argnums=(1, 2))(ref, params, x, mask)
        gb = jax.grad(_kept, argnums=(1, 2))(fused, params, x, mask)
        for u, v in zip(jax.tree.leaves(ga), jax.tree.leaves(gb), strict=True):
            scale = max(1.0, float(np.abs(np.asarray(u)).max()))
            np.testing.assert_allclose(np.asarray(u) / scale, np.asarray(v) / scale, atol=2e-5)
    # the encoder layer's self-attention runs the kernel (91 tokens, goal tokens masked)
    calls = []
    real = policy.pallas_attention
    def spy(q, k, v, key_mask=None):
        calls.append(key_mask is not None)
        return real(q, k, v, key_mask=key_mask)

    layer = policy.EncoderLayer(cfg_p)
    x = jp.asarray(rng.normal(size=(2, 91, CFG.d_model)), jp.float32)
    mask = jp.ones((2, 91), bool).at[:, 80:].set(False)
    p = layer.init(jax.random.PRNGKey(3), x, mask)
    policy.pallas_attention = spy
    try:
        layer.apply(p, x, mask)
    finally:
        policy.pallas_attention = real
    assert calls == [True]


def test_pallas_block_attention_matches_flax():
    """``model.attention=pallas_block`` (our one-tile Pallas kernel, its interpreter on the
    CPU; partial tiles masked in the kernel, nothing padded): Flax's outputs and gradients
    (inputs, every parameter, non-zero biases) with the same parameters, for 16 queries
    against 91 keys, 4 against 91 and a self-attention over 91 tokens with a key mask in
    float32, 16 against 91 in bf16; the kernel runs in each (a spy counts it)."""
    from s2e_jax.models import block_attention
    from s2e_jax.models.policy import attention

    assert block_attention.supports(16, 91, 16) and block_attention.supports(128, 128, 32)
    assert block_attention.supports(16, 91, 96) and block_attention.supports(91, 91, 24)
    assert not block_attention.supports(16, 129, 16) and not block_attention.supports(16, 91, 257)
    rng = np.random.default_rng(6)
    calls = []
    real = block_attention.block_attention
    def spy(q, k, v, key_mask=None):
        calls.append((q.shape[1], k.shape[1], key_mask is not None))
        return real(q, k, v, key_mask)

    cases = {"float32": ((16, 91, False), (4, 91, False), (91, 91, True)),
             "bfloat16": ((16, 91, False),)}
    for dtype, tol in (("float32", 2e-5), ("bfloat16", 3e-2)):
        cfg = dataclasses.replace(CFG, dtype=dtype)
        cfg_p = dataclasses.replace(cfg, attention="pallas_block")
        for q_len, k_len, masked in cases[dtype]:
            q, kv, mask, ref, params = _attention_case(rng, cfg, q_len, k_len, masked,
                                                       self_attention=q_len == k_len)
            fused = attention(cfg_p, CFG.heads, "a")
            n0 = len(calls)
            block_attention.block_attention = spy
            try:
                b = fused.apply(params, q, kv, mask=mask)
                gb = jax.grad(_total, argnums=(1, 2))(fused, params, q, kv, mask)
            finally:
                block_attention.block_attention = real
            assert calls[n0:] == [(q_len, k_len, masked)] * 2, calls[n0:]
            _assert_matches_flax(ref, params, q, kv, mask, b, gb, dtype, tol)


def _kernel_against_xla(mask, w):
    """``loss(fn, q, k, v)`` (outputs weighted by ``w``), our kernel and
    ``jax.nn.dot_product_attention`` (XLA's), both with the key mask ``mask [B, K]``."""
    from s2e_jax.models import block_attention

    def loss(fn, q, k, v):
        return jp.sum(fn(q, k, v) * w)

    def ours(q, k, v):
        return block_attention.block_attention(q, k, v, mask)

    def reference(q, k, v):
        return jax.nn.dot_product_attention(q, k, v, mask=mask[:, None, None, :],
                                            implementation="xla")

    return loss, ours, reference


def test_pallas_block_attention_masks_a_partial_head_dimension():
    """A head dimension that is not a power of two (24 in a 32-column tile; the `paper`
    model's is 96): the kernel (Pallas' interpreter, which fills what lies outside the array
    with garbage) against ``jax.nn.dot_product_attention``, outputs and the gradients of q,
    k and v, 12 queries against 91 keys with a key mask, float32."""

    rng = np.random.default_rng(11)
    q, k, v = (jp.asarray(rng.normal(size=(2, n, 3, 24)), jp.float32) for n in (12, 91, 91))
    mask = jp.asarray(rng.random((2, 91)) < 0.6).at[:, 0].set(True)
    w = jp.asarray(rng.normal(size=(2, 12, 3, 24)), jp.float32)

    loss, ours, reference = _kernel_against_xla(mask, w)

    np.testing.assert_allclose(ours(q, k, v), reference(q, k, v), atol=2e-5, rtol=2e-5)
    got = jax.grad(lambda *a: loss(ours, *a), argnums=(0, 1, 2))(q, k, v)
    want = jax.grad(lambda *a: loss(reference, *a), argnums=(0, 1, 2))(q, k, v)
    for g, r in zip(got, want, strict=True):
        np.testing.assert_allclose(g, r, atol=2e-5, rtol=2e-4)


def test_pallas_block_attention_backward_skips_constant_keys():
    """Keys and values that are constants of the differentiation (the RAM-PPO update's base
    cross-attentions: a frozen projection of the stored memory) take the query-only
    backward kernel: the query gradient against ``jax.nn.dot_product_attention``'s, 16
    queries against 91 masked keys in float32; with the values differentiated too, the full
    kernel (and its gradients) again."""

    rng = np.random.default_rng(12)
    q, k, v = (jp.asarray(rng.normal(size=(2, n, 2, 16)), jp.float32) for n in (16, 91, 91))
    mask = jp.asarray(rng.random((2, 91)) < 0.6).at[:, 0].set(True)
    w = jp.asarray(rng.normal(size=(2, 16, 2, 16)), jp.float32)

    loss, ours, reference = _kernel_against_xla(mask, w)

    for argnums in ((0,), (0, 2)):
        grad = jax.grad(lambda *a: loss(ours, *a), argnums=argnums)
        text = str(jax.make_jaxpr(grad)(q, k, v))
        assert ("block_attention_backward_query" in text) == (argnums == (0,))
        want = jax.grad(lambda *a: loss(reference, *a), argnums=argnums)(q, k, v)
        for g, r in zip(grad(q, k, v), want, strict=True):
            np.testing.assert_allclose(g, r, atol=2e-5, rtol=2e-4)


def test_pallas_block_attention_lowers_for_triton(cuda_export):
    """Without a GPU: the kernels (forward, and the backward through the custom VJP) pass
    Pallas' Triton lowering for a CUDA export (masked loads and stores of a 91-token sequence
    in its 128-row tile, a key mask, bf16 and float32; the decoder's 16 queries and the
    encoder's 91, whose 128 x 128 tile launches 8 warps; the `paper` model's head dimension,
    96, in a 128-column tile), one Triton call per kernel."""
    from s2e_jax.models import block_attention

    def loss(q, k, v, m):
        return block_attention.block_attention(q, k, v, m).astype(jp.float32).sum()

    for dtype, q_len, d in ((jp.float32, 16, 32), (jp.bfloat16, 16, 32), (jp.bfloat16, 91, 32),
                            (jp.bfloat16, 16, 96)):
        q = jax.ShapeDtypeStruct((2, q_len, 4, d), dtype)
        kv = jax.ShapeDtypeStruct((2, 91, 4, d), dtype)
        mask = jax.ShapeDtypeStruct((2, 91), jp.bool_)
        for fn, kernels in ((block_attention.block_attention, 1),
                            (jax.grad(loss, argnums=(0, 1, 2)), 2)):
            text = cuda_export(fn, q, kv, kv, mask)
            assert text.count("stablehlo.custom_call @__gpu$xla.gpu.triton") == kernels
            assert "block_attention_forward" in text
            assert ("block_attention_backward" in text) == (kernels == 2)
        # constant keys and values: the query-only backward kernel
        text = cuda_export(jax.grad(lambda q, k, v, m: loss(q, k, v, m)), q, kv, kv, mask)
        assert text.count("stablehlo.custom_call @__gpu$xla.gpu.triton") == 2
        assert "block_attention_backward_query" in text


def test_folded_cross_attention_matches_flax():
    """``model.cross_attention=fold`` (the key and value projections folded into the queries
    and the output): Flax's multi-head attention's parameters, created alike (same tree and
    values from one key), and its outputs and gradients (parameters and inputs) to float32
    rounding, with non-zero biases, with and without a key mask; a bad value is refused."""
    from s2e_jax.models.policy import CrossAttention

    rng = np.random.default_rng(0)
    fold = dataclasses.replace(CFG, cross_attention="fold")
    q = jp.asarray(rng.normal(size=(2, 4, CFG.d_model)), jp.float32)
    mem = jp.asarray(rng.normal(size=(2, 7, CFG.d_model)), jp.float32)
    keep = jp.asarray(rng.random((2, 7)) < 0.6).at[:, 0].set(True)
    ref, folded = CrossAttention(CFG), CrossAttention(fold)
    for mask in (None, keep):
        p = ref.init(jax.random.PRNGKey(1), q, mem, mask)
        p_fold = folded.init(jax.random.PRNGKey(1), q, mem, mask)
        assert jax.tree.structure(p) == jax.tree.structure(p_fold)
        for x, y in zip(jax.tree.leaves(p), jax.tree.leaves(p_fold), strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        # biases of the key (dropped: the softmax does not see it) and value (added after)
        p = jax.tree.map(lambda x: x + jp.asarray(rng.normal(size=x.shape) * 0.3, x.dtype), p)
        a, b = ref.apply(p, q, mem, mask), folded.apply(p, q, mem, mask)
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5)
        weights = jp.asarray(rng.normal(size=a.shape), jp.float32)

        def total(p, x, m, net, mask=mask, weights=weights):
            return (net.apply(p, x, m, mask) * weights).sum()

        ga = jax.grad(total, argnums=(0, 1, 2))(p, q, mem, ref)
        gb = jax.grad(total, argnums=(0, 1, 2))(p, q, mem, folded)
        for x, y in zip(jax.tree.leaves(ga), jax.tree.leaves(gb), strict=True):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-4, atol=1e-4)
    with pytest.raises(ConfigError, match="project, fold"):
        check(dataclasses.replace(CFG, cross_attention="fused"))


def test_lean_attention_matches_flax():
    """``model.attention_bias=outputs`` (the key bias dropped, the value bias added to the
    outputs): against Flax's ``nn.MultiHeadDotProductAttention`` itself, the same parameter
    tree and values from one key, and its outputs and gradients to float32 rounding with
    non-zero biases: a self-attention masking queries and keys (Flax's kernel) and a
    cross-attention with a key mask (Flax's and XLA's kernels). The key bias gets exactly
    no gradient (Flax's: zero up to rounding); a bad value is refused."""
    from flax import linen as nn

    from s2e_jax.models.policy import LeanAttention

    rng = np.random.default_rng(3)
    d, h = CFG.d_model, CFG.heads
    q = jp.asarray(rng.normal(size=(2, 5, d)), jp.float32)
    mem = jp.asarray(rng.normal(size=(2, 7, d)), jp.float32)
    keep = jp.asarray(rng.random((2, 7)) < 0.6).at[:, 0].set(True)
    qkeep = jp.asarray(rng.random((2, 5)) < 0.6).at[:, 0].set(True)
    cases = (("flax", q, q, qkeep[:, None, :, None] & qkeep[:, None, None, :]),
             ("flax", q, mem, keep[:, None, None, :]), ("xla", q, mem, keep[:, None, None, :]),
             ("xla", q, mem, None))
    ref = nn.MultiHeadDotProductAttention(num_heads=h)
    for kernel, x, kv, mask in cases:
        lean = LeanAttention(dataclasses.replace(CFG, attention=kernel,
                                                 attention_bias="outputs"), h)
        p = ref.init(jax.random.PRNGKey(1), x, kv, mask=mask)
        p_lean = lean.init(jax.random.PRNGKey(1), x, kv, mask=mask)
        assert jax.tree.structure(p) == jax.tree.structure(p_lean)
        for a, b in zip(jax.tree.leaves(p), jax.tree.leaves(p_lean), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        p = jax.tree.map(lambda t: t + jp.asarray(rng.normal(size=t.shape) * 0.3, t.dtype), p)
        a, b = ref.apply(p, x, kv, mask=mask), lean.apply(p, x, kv, mask=mask)
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5)
        weights = jp.asarray(rng.normal(size=a.shape), jp.float32)

        def total(p, x, kv, net, mask=mask, weights=weights):
            return (net.apply(p, x, kv, mask=mask) * weights).sum()

        ga = jax.grad(total, argnums=(0, 1, 2))(p, x, kv, ref)
        gb = jax.grad(total, argnums=(0, 1, 2))(p, x, kv, lean)
        for a, b in zip(jax.tree.leaves(ga), jax.tree.leaves(gb), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-4)
        assert not np.any(np.asarray(gb[0]["params"]["key"]["bias"]))
        assert np.any(np.asarray(gb[0]["params"]["value"]["bias"]))
    with pytest.raises(ConfigError, match="keys, outputs"):
        check(dataclasses.replace(CFG, attention_bias="tokens"))
    # exports written before the option load with Flax's placement
    from s2e_jax.config import from_dict
    from s2e_jax.models.config import ModelConfig

    saved = {k: v for k, v in dataclasses.asdict(CFG).items() if k != "attention_bias"}
    assert from_dict(ModelConfig, saved).attention_bias == "keys"


def test_lean_attention_in_the_whole_policy():
    """The RL policy (RAM branches open) with ``attention_bias=outputs`` everywhere: the same
    heads as Flax's form from the same parameters, and no addition over a ``[B, N, h, e]``
    projection of the memory is left in the traced decoder (Flax's form has 4 per decoder
    layer: the base and RAM cross-attentions' keys and values)."""
    from s2e_jax.models.rl import RLPolicy

    lean_cfg = dataclasses.replace(CFG, attention_bias="outputs")
    rl, lean = RLPolicy(CFG), RLPolicy(lean_cfg)
    goal = jp.array([3, 3, 3])
    rp = jax.jit(rl.init)(jax.random.PRNGKey(2), _obs(), goal, ANCHORS)
    rp = jax.tree_util.tree_map_with_path(
        lambda path, x: x + 0.05 if any(k in str(path) for k in ("gate", "bias")) else x, rp)
    a, b = rl.apply(rp, _obs(), goal, ANCHORS), lean.apply(rp, _obs(), goal, ANCHORS)
    for x, y in ((a[0].mean, b[0].mean), (a[0].logits, b[0].logits), (a[2], b[2])):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-4, atol=1e-4)
    memory, mask = rl.apply(rp, _obs(), goal, method=RLPolicy.encode)
    n, e = memory.shape[1], CFG.d_model // CFG.heads

    def memory_adds(net):
        jaxpr = jax.make_jaxpr(lambda p: net.apply(p, memory, mask, ANCHORS,
                                                   method=RLPolicy.heads))(rp)

        def walk(j):
            for eq in j.eqns:
                if eq.primitive.name == "add" and eq.outvars[0].aval.shape == (3, n, CFG.heads, e):
                    yield eq
                for sub in jax.extend.core.jaxprs_in_params(eq.params):
                    yield from walk(sub)
        return len(list(walk(jaxpr.jaxpr)))

    assert memory_adds(rl) == 4 * CFG.decoder_layers
    assert memory_adds(lean) == 0


def test_folded_cross_attention_in_the_whole_policy(model_params):
    """The whole policy with every decoder cross-attention folded (RAM branches too): the
    same heads in every goal mode as projected, from the same parameters."""
    from s2e_jax.models.rl import RLPolicy

    model, params = model_params
    folded = S2EPolicy(dataclasses.replace(CFG, cross_attention="fold"))
    for m in (jp.array([0, 1, 2]), jp.array([3, 3, 3])):
        a = jax.jit(model.apply)(params, _obs(), ANCHORS, m)
        b = jax.jit(folded.apply)(params, _obs(), ANCHORS, m)
        for k in ("logits", "mean", "log_std", "scale"):
            np.testing.assert_allclose(np.asarray(a[k]), np.asarray(b[k]), rtol=1e-4,
                                       atol=1e-4)
    rl = RLPolicy(CFG)
    goal = jp.array([3, 3, 3])
    rp = jax.jit(rl.init)(jax.random.PRNGKey(2), _obs(), goal, ANCHORS)
    # open the RAM branches' gates so that their folded attentions count
    rp = jax.tree_util.tree_map_with_path(
        lambda path, x: x + 0.05 if any("gate" in str(k) for k in path) else x, rp)
    a = rl.apply(rp, _obs(), goal, ANCHORS)
    for form in ("fold", "fold_ram"):   # every cross-attention, the RAM branches' only
        b = RLPolicy(dataclasses.replace(CFG, cross_attention=form)).apply(
            rp, _obs(), goal, ANCHORS)
        np.testing.assert_allclose(np.asarray(a[0].mean), np.asarray(b[0].mean), rtol=1e-4,
                                   atol=1e-4)
        np.testing.assert_allclose(np.asarray(a[0].logits), np.asarray(b[0].logits),
                                   rtol=1e-4, atol=1e-4)
        assert not np.array_equal(np.asarray(a[0].mean), np.asarray(b[0].mean))  # folded


def test_memory_padding_keeps_the_outputs(model_params):
    """``model.memory_multiple=16`` pads the encoder's 83 tokens with 13 masked ones: the same
    parameters, every head, the pooled context and the parameter gradient as without it, in
    every goal mode; the padding sits at the end, masked; a multiple below 1 is refused."""
    model, params = model_params
    padded = S2EPolicy(dataclasses.replace(CFG, memory_multiple=16))
    modes = jp.array([0, 1, 2])
    p16 = jax.jit(padded.init)(jax.random.PRNGKey(0), _obs(), ANCHORS, modes)
    assert jax.tree.map(jp.shape, p16) == jax.tree.map(jp.shape, params)
    for m in (modes, jp.array([3, 3, 3])):
        a = jax.jit(model.apply)(params, _obs(), ANCHORS, m)
        b = jax.jit(padded.apply)(params, _obs(), ANCHORS, m)
        for k in ("logits", "mean", "log_std", "rho", "scale", "context"):
            np.testing.assert_allclose(np.asarray(a[k]), np.asarray(b[k]), rtol=1e-5,
                                       atol=1e-5)
    memory, mask = jax.jit(lambda p, o, g: padded.apply(p, o, g, method=S2EPolicy.encode))(
        params, _obs(), modes)
    n = CFG.context + CFG.patch_grid**2 + 1 + CFG.goal_grid**2
    assert n == 83 and memory.shape[1] == 96 and mask.shape == (3, 96)
    assert not np.asarray(mask[:, n:]).any() and np.asarray(mask[:, : n - 17]).all()

    def total(p, net):
        return net.apply(p, _obs(), ANCHORS, modes)["mean"].sum()

    ga, gb = jax.jit(jax.grad(total, argnums=0), static_argnums=1)(params, model), \
        jax.jit(jax.grad(total, argnums=0), static_argnums=1)(params, padded)
    for x, y in zip(jax.tree.leaves(ga), jax.tree.leaves(gb), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-4, atol=1e-5)
    with pytest.raises(ConfigError, match="memory_multiple"):
        check(dataclasses.replace(CFG, memory_multiple=0))


def test_a_fixed_goal_mode_drops_the_masked_keys(model_params):
    """``key_runs`` names the tokens that encode's key mask keeps for a fixed goal mode (with
    and without padding); the decoder on those tokens alone, without a mask, gives the same
    heads as on the whole memory with its mask."""
    from s2e_jax.models.policy import keep_keys, key_runs

    model, params = model_params
    for multiple in (1, 16):
        cfg = dataclasses.replace(CFG, memory_multiple=multiple)
        net = S2EPolicy(cfg)
        enc = jax.jit(lambda p, o, g, n=net: n.apply(p, o, g, method=S2EPolicy.encode))
        dec = jax.jit(lambda p, m, k, n=net: n.apply(p, m, k, ANCHORS,
                                                     method=S2EPolicy.decode)[0])
        for mode in range(4):
            memory, mask = enc(params, _obs(), jp.full((3,), mode))
            runs = key_runs(cfg, mode)
            kept = np.zeros(memory.shape[1], bool)
            for a, b in runs:
                kept[a:b] = True
            np.testing.assert_array_equal(np.asarray(mask), np.broadcast_to(kept, mask.shape))
            short = keep_keys(memory, runs)
            assert short.shape[1] == kept.sum() == 66 + (mode >= 2) + 16 * (mode % 2)
            a, b = dec(params, memory, mask), dec(params, short, None)
            for k in ("logits", "mean", "log_std", "rho", "scale"):
                np.testing.assert_allclose(np.asarray(a[k]), np.asarray(b[k]), rtol=1e-5,
                                           atol=1e-5)
    # goal both, no padding: every token kept, the memory passed through as it is
    memory = jp.zeros((2, 83, CFG.d_model))
    assert key_runs(CFG, 3) == ((0, 83),) and keep_keys(memory, ((0, 83),)) is memory


def test_symmetric_conv_padding_same_shapes_other_features(model_params):
    """``model.conv_padding=symmetric`` pads each stride-2 convolution by one pixel on both
    sides (SAME: none before, one after): the same parameters and map sizes, another
    function; a model config saved without the key loads as ``same`` (every export before
    it); an unknown value is refused."""
    from s2e_jax.config import from_dict
    from s2e_jax.models.config import ModelConfig

    model, params = model_params
    sym = S2EPolicy(dataclasses.replace(CFG, conv_padding="symmetric"))
    frames = _obs()["frames"][:, 0]
    a = jax.jit(lambda p, x: model.apply(p, x, method=S2EPolicy.frame_features))(params, frames)
    b = jax.jit(lambda p, x: sym.apply(p, x, method=S2EPolicy.frame_features))(params, frames)
    assert a.shape == b.shape == (3, CFG.image_size // 2, CFG.image_size // 2,
                                  CFG.cnn_widths[-1])
    assert not np.allclose(np.asarray(a), np.asarray(b), atol=1e-3)
    saved = {k: v for k, v in dataclasses.asdict(CFG).items() if k != "conv_padding"}
    assert from_dict(ModelConfig, saved).conv_padding == "same"
    with pytest.raises(ConfigError, match="same, symmetric"):
        check(dataclasses.replace(CFG, conv_padding="valid"))


def test_vit_encoder_behind_the_same_interface():
    cfg = dataclasses.replace(CFG, encoder="vit", vit_patch=2, vit_layers=1)
    check(cfg)
    model = S2EPolicy(cfg)
    params = jax.jit(model.init)(jax.random.PRNGKey(0), _obs(), ANCHORS, jp.array([0, 1, 3]))
    out = jax.jit(model.apply)(params, _obs(), ANCHORS, jp.array([3, 3, 3]))
    assert out["mean"].shape == (CFG.decoder_layers, 3, CFG.num_anchors, CFG.horizon, 2)
    assert "patch_embed" in params["params"]["visual_encoder"]
    with pytest.raises(ConfigError, match="vit_patch"):
        check(dataclasses.replace(cfg, vit_patch=3))


def test_gmm_action_static_and_traced_flag_by_hand():
    """Two modes, weights 0.6 / 0.4, means (1, 0) / (0, 1), std 0.01, scales 2 / 3: the most
    likely action is (2, 0) from mode 0; draws take mode 1 40% of the time, near (0, 3). A
    traced ``sample`` flag (one program for both ways) gives the same as the Python bool."""
    from s2e_jax import distributions as dist

    gmm = dist.GMM(logits=jp.log(jp.array([[0.6, 0.4]])),
                   mean=jp.array([[[[1.0, 0.0]], [[0.0, 1.0]]]]),
                   log_std=jp.full((1, 2, 1, 2), jp.log(0.01)), rho=jp.zeros((1, 2, 1)))
    scale = jp.array([[2.0, 3.0]])
    wp, mode = inference.gmm_action(gmm, scale, jax.random.PRNGKey(0), False)
    np.testing.assert_allclose(np.asarray(wp), [[[2.0, 0.0]]])
    assert int(mode[0]) == 0
    traced = jax.jit(lambda s, k: inference.gmm_action(gmm, scale, k, s))
    keys = jax.random.split(jax.random.PRNGKey(1), 4000)
    for flag in (False, True):
        a = jax.vmap(lambda k, f=flag: inference.gmm_action(gmm, scale, k, f))(keys)
        b = jax.vmap(lambda k, f=flag: traced(jp.asarray(f), k))(keys)
        np.testing.assert_array_equal(np.asarray(a[1]), np.asarray(b[1]))
        np.testing.assert_allclose(np.asarray(a[0]), np.asarray(b[0]), atol=1e-6)
    wp, mode = (np.asarray(x) for x in b)
    assert abs(mode.mean() - 0.4) < 0.03
    for m, want in ((1, [0.0, 3.0]), (0, [2.0, 0.0])):        # within 5 std of the mean
        got = wp[mode[:, 0] == m][:, 0, 0]
        np.testing.assert_allclose(got, np.broadcast_to(want, got.shape), atol=0.15)


def test_goal_mode_names_values_and_error():
    from s2e_jax.models.config import GoalMode
    assert [(m.name, int(m)) for m in GoalMode] == [("NONE", 0), ("IMAGE", 1), ("POINT", 2),
                                                    ("BOTH", 3)]
    assert GoalMode.parse("point") is GoalMode.POINT
    with pytest.raises(ValueError, match="goal must be one of.*'sideways'"):
        GoalMode.parse("sideways")


def test_bf16_cnn_keeps_its_maps_in_bf16():
    """model.dtype=bfloat16: every stage of the CNN (norm and activation included) stays in
    bf16, the parameters float32, and the map agrees with the float32 encoder's on the same
    parameters to bf16 precision."""
    from s2e_jax.models.policy import CNNEncoder

    frames = jp.asarray(np.random.default_rng(1).integers(0, 255, (2, 16, 16, 3)), jp.uint8)
    ref_enc, enc = CNNEncoder(CFG), CNNEncoder(dataclasses.replace(CFG, dtype="bfloat16"))
    params = ref_enc.init(jax.random.PRNGKey(0), frames)
    out, inter = enc.apply(params, frames, capture_intermediates=True, mutable=["intermediates"])
    norms = {k: v["__call__"][0] for k, v in inter["intermediates"].items() if "norm" in k}
    assert norms and {str(v.dtype) for v in norms.values()} == {"bfloat16"}
    assert out.dtype == jp.bfloat16
    assert {str(x.dtype) for x in jax.tree.leaves(params)} == {"float32"}
    ref = ref_enc.apply(params, frames)
    err = np.abs(np.asarray(out, np.float32) - np.asarray(ref))
    assert err.max() < 0.05 * np.abs(np.asarray(ref)).max() and err.mean() < 0.01
    # norm_dtype=float32: the earlier bf16 behaviour (float32 maps out of every norm)
    old = CNNEncoder(dataclasses.replace(CFG, dtype="bfloat16", norm_dtype="float32"))
    _, inter = old.apply(params, frames, capture_intermediates=True, mutable=["intermediates"])
    assert {str(v["__call__"][0].dtype) for k, v in inter["intermediates"].items()
            if "norm" in k} == {"float32"}
    with pytest.raises(ConfigError, match="norm_dtype"):
        check(dataclasses.replace(CFG, norm_dtype="float16"))
