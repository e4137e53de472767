"""RAM + PPO end to end at a tiny size: runs, keeps the frozen weights bitwise, resumes exactly."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jp
import numpy as np
import pytest

from s2e_jax import finetune
from s2e_jax.checkpoint import Checkpointer
from s2e_jax.config import ConfigError
from s2e_jax.models.config import named

pytestmark = pytest.mark.slow   # job-level: `make test-fast` skips this file

MODEL = dataclasses.replace(named("tiny"), num_anchors=4)   # conftest's `exported` model


def _cfg(policy, out, iterations):
    base = finetune.presets()["tiny"]
    return dataclasses.replace(base, policy=policy, scratch=False, mode="ram", out_dir=str(out),
                               iterations=iterations, checkpoint_every=1)


def _final(cfg, run_dir):
    s = finetune.Setup(cfg)
    ts, env = finetune.init_state(cfg, s)
    with Checkpointer(run_dir / "checkpoints", async_save=False) as ck:
        return ck.restore({"train": ts, "env": env}).state


def test_ram_ppo_runs_freezes_and_resumes(exported, tmp_path):
    policy, pre = exported
    cfg = _cfg(policy, tmp_path / "a", 2)
    last = finetune.run(cfg).metrics
    for k in ("ppo/loss", "ppo/approx_kl", "ppo/entropy", "reward/goal_coarse"):
        assert np.isfinite(last[k]), k
    assert last["layouts_seen"] >= cfg.envs
    (run_a,) = (tmp_path / "a").iterdir()
    a = _final(cfg, run_a)
    # frozen: encoder, self-attention, the original cross-attention, heads -> bitwise equal
    base = a["train"].params["base"]
    for name, sub in pre.items():
        got = base[name]
        if isinstance(got, dict) and "ram" in got:
            got = {k: v for k, v in got.items() if k != "ram"}
        for x, y in zip(jax.tree.leaves(sub), jax.tree.leaves(got), strict=True):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes(), name
    # the RAM gates moved away from zero
    gate = base["decoder0"]["ram"]["gate_out"]["kernel"]
    assert np.abs(np.asarray(gate)).max() > 0
    # stop after one iteration, resume for the second: identical to the straight run
    cfg_b = _cfg(policy, tmp_path / "b", 1)
    finetune.run(cfg_b)
    (run_b,) = (tmp_path / "b").iterdir()
    finetune.run(dataclasses.replace(cfg_b, iterations=2, resume=str(run_b)))
    b = _final(cfg_b, run_b)
    for x, y in zip(jax.tree.leaves(a["train"]), jax.tree.leaves(b["train"]), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_bad_inputs(exported, tmp_path):
    with pytest.raises(ConfigError, match="policy"):
        finetune.Setup(dataclasses.replace(finetune.presets()["tiny"], scratch=False))
    with pytest.raises(ConfigError, match="minibatch"):
        finetune.Setup(dataclasses.replace(_cfg(exported[0], tmp_path, 1),
                                           ppo=dataclasses.replace(
                                               finetune.presets()["tiny"].ppo, minibatch=7)))
    with pytest.raises(ConfigError, match="minibatches=3"):
        finetune.Setup(dataclasses.replace(_cfg(exported[0], tmp_path, 1),
                                           ppo=dataclasses.replace(
                                               finetune.presets()["tiny"].ppo, minibatches=3)))


def test_minibatch_count_sets_the_size():
    """minibatches=k splits envs x horizon samples into k minibatches (the paper's 64 envs x
    32 steps / 512 = 4), whatever the world count; 0 keeps the fixed size."""
    from s2e_jax.ppo import PPOConfig, minibatch_size

    assert minibatch_size(PPOConfig(minibatches=4), 64) == 512
    assert minibatch_size(PPOConfig(minibatches=4), 4096) == 32768
    assert minibatch_size(PPOConfig(minibatch=512), 4096) == 512


def test_time_box_checkpoints_and_the_run_exports_as_an_rl_policy(exported, tmp_path,
                                                                   monkeypatch):
    """max_minutes stops after the iteration that passes it, with a checkpoint; s2e export of
    the finetuning run gives an ``rl`` policy holding the checkpointed parameters, without
    building an environment."""
    import json

    from envs.sidewalk import SidewalkEnv
    from s2e_jax.export import ExportConfig
    from s2e_jax.export import run as export_run
    from s2e_jax.restore import load_any

    policy, _ = exported
    cfg = dataclasses.replace(_cfg(policy, tmp_path, 50), checkpoint_every=100,
                              max_minutes=1e-6)
    finetune.run(cfg)
    (run,) = tmp_path.iterdir()
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1] and rows[0]["wall_s"] > 0
    state = _final(cfg, run)
    assert int(state["train"].iteration) == 1

    def no_env(*a, **k):
        raise AssertionError("restoring a run built an environment")

    monkeypatch.setattr(SidewalkEnv, "__init__", no_env)
    params, _, model, header = load_any(export_run(ExportConfig(run=str(run))))
    assert header["kind"] == "rl" and header["spacing"] == cfg.spacing and model == MODEL
    for x, y in zip(jax.tree.leaves(state["train"].params), jax.tree.leaves(params),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_sigterm_stops_with_a_checkpoint(exported, tmp_path, monkeypatch):
    """A SIGTERM (``timeout``, pre-emption) that arrives mid-run ends it after the current
    iteration with a checkpoint, instead of killing it with the work unsaved."""
    import os
    import signal

    policy, _ = exported
    traced, sent = finetune.iteration, []

    def iteration_then_sigterm(*a, **k):     # runs while the first iteration is traced
        if not sent:                         # once: a second signal is not caught
            sent.append(os.kill(os.getpid(), signal.SIGTERM))
        return traced(*a, **k)

    monkeypatch.setattr(finetune, "iteration", iteration_then_sigterm)
    before = signal.getsignal(signal.SIGTERM)
    cfg = dataclasses.replace(_cfg(policy, tmp_path, 50), checkpoint_every=100)
    finetune.run(cfg)
    assert signal.getsignal(signal.SIGTERM) == before     # the handler is put back
    (run,) = tmp_path.iterdir()
    assert int(_final(cfg, run)["train"].iteration) == 1


def test_init_log_std_sets_the_exploration_sigma(exported, tmp_path):
    """init_log_std writes the std head's bias: every mode's log sigma equals it at init."""
    from s2e_jax.models.rl import RLPolicy

    cfg = dataclasses.replace(_cfg(exported[0], tmp_path, 1), init_log_std=-1.5)
    s = finetune.Setup(cfg)
    np.testing.assert_array_equal(np.asarray(s.params["std_head"]["bias"]), -1.5)
    ts, env = finetune.init_state(cfg, s)
    obs = jax.tree.map(lambda x: x[:1], {k: v for k, v in env.obs.items() if k != "depth"})
    from s2e_jax.models.inference import model_obs

    gmm, _, _ = s.rl.apply({"params": s.params}, model_obs(obs, cfg.spacing), jp.array([3]),
                           s.anchors, method=RLPolicy.__call__)
    np.testing.assert_allclose(np.asarray(gmm.log_std), -1.5, atol=1e-6)



def test_per_part_kl_budget_keeps_two_learning_rates(exported, tmp_path):
    """ppo.kl_budget=per_part needs ratio=factored (a ConfigError before any compile); its
    state holds (rest, mode) Adam moments and lr [2]; an update keeps the frozen leaves
    bitwise, moves the RAM branch and logs the mode's lr and surrogate."""
    base = _cfg(exported[0], tmp_path, 1)
    with pytest.raises(ConfigError, match="ratio=factored"):
        finetune.Setup(dataclasses.replace(base, ppo=dataclasses.replace(
            base.ppo, kl_budget="per_part")))
    cfg = dataclasses.replace(base, ppo=dataclasses.replace(
        base.ppo, kl_budget="per_part", ratio="factored"))
    s = finetune.Setup(cfg)
    ts, env = finetune.init_state(cfg, s)
    assert ts.lr.shape == (2,) and len(ts.opt_state) == 2
    _, flat, _, (_, k_perm) = jax.jit(lambda t, e: finetune.rollout(cfg, s, t, e))(ts, env)
    params, _, lr, m = jax.jit(lambda t, f, k: finetune.update(cfg, s, t, f, k))(ts, flat,
                                                                               k_perm)
    assert lr.shape == (2,) and int(m["ppo/skipped_updates"]) == 0
    for k in ("ppo/lr_mode", "ppo/policy_loss_mode", "ppo/approx_kl_mode"):
        assert np.isfinite(float(m[k])), k
    assert cfg.ppo.lr_min <= float(m["ppo/lr_mode"]) <= cfg.ppo.lr_max
    moved = [not np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(
        jax.tree.leaves(ts.params), jax.tree.leaves(params), strict=True)]
    flags = jax.tree.leaves(s.mask)
    assert any(mv for mv, f in zip(moved, flags, strict=True) if f)
    assert not any(mv for mv, f in zip(moved, flags, strict=True) if not f)


def test_bfloat16_compute_keeps_float32_params_and_heads(exported, tmp_path):
    """dtype=bfloat16: parameters and the GMM stay float32; the outputs differ from the
    float32 policy's (bf16 compute) but agree to bf16 precision."""
    from s2e_jax.models.inference import model_obs
    from s2e_jax.models.rl import RLPolicy

    cfg32 = _cfg(exported[0], tmp_path, 1)
    s32 = finetune.Setup(cfg32)
    s16 = finetune.Setup(dataclasses.replace(cfg32, dtype="bfloat16"))
    assert s16.model_cfg.dtype == "bfloat16" and s32.model_cfg.dtype == "float32"
    assert {str(x.dtype) for x in jax.tree.leaves(s16.params)} == {"float32"}
    _, env = finetune.init_state(cfg32, s32)
    obs = model_obs({k: v for k, v in env.obs.items() if k != "depth"}, cfg32.spacing)
    goal = jp.full((obs["frames"].shape[0],), 3)
    out = {}
    for name, s in (("f32", s32), ("bf16", s16)):
        memory, mask = s.rl.apply({"params": s32.params}, obs, goal, method=RLPolicy.encode)
        gmm, scale, value = s.rl.apply({"params": s32.params}, memory, mask, s.anchors,
                                       method=RLPolicy.heads)
        out[name] = memory, gmm, scale, value
    assert not np.array_equal(np.asarray(out["bf16"][0]), np.asarray(out["f32"][0]))
    # the rollout stores the memory in the compute dtype: the decoder's outputs are the same
    # bit for bit (its attentions cast the memory so anyway), the buffer half the size
    memory, mask = s16.rl.apply({"params": s32.params}, obs, goal, method=RLPolicy.encode)
    half = finetune.compute_memory(s16, memory)
    assert memory.dtype == jp.float32 and half.dtype == jp.bfloat16
    assert finetune.compute_memory(s32, memory).dtype == jp.float32
    g_full = s16.rl.apply({"params": s32.params}, memory, mask, s16.anchors,
                          method=RLPolicy.heads)[0]
    g_half = s16.rl.apply({"params": s32.params}, half, mask, s16.anchors,
                          method=RLPolicy.heads)[0]
    for a, b in ((g_full.mean, g_half.mean), (g_full.logits, g_half.logits),
                 (g_full.log_std, g_half.log_std)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    act = finetune._act(s16, s32.params, obs, memory, mask, jax.random.PRNGKey(0), cfg32)
    assert act.stored.dtype == jp.bfloat16
    g32, g16 = out["f32"][1], out["bf16"][1]
    assert g16.mean.dtype == jp.float32 and out["bf16"][3].dtype == jp.float32
    np.testing.assert_allclose(np.asarray(g16.mean), np.asarray(g32.mean), atol=0.1)
    np.testing.assert_allclose(np.asarray(jax.nn.softmax(g16.logits)),
                               np.asarray(jax.nn.softmax(g32.logits)), atol=0.05)
    # attention=: the kernel only (same parameters, same heads); cudnn needs bf16
    sp = finetune.Setup(dataclasses.replace(cfg32, attention="policy"))   # the export's
    # the default, auto: XLA's kernel off a GPU (test_auto_attention_is_pallas_on_a_gpu)
    assert s32.model_cfg.attention == "xla" and sp.model_cfg.attention == "flax"
    heads = {}
    # pallas: the encoder's masked self-attention through Pallas' kernel (its interpreter)
    spl = finetune.Setup(dataclasses.replace(cfg32, attention="pallas"))
    for name, s in (("xla", s32), ("flax", sp), ("pallas", spl)):
        memory, mask = s.rl.apply({"params": s32.params}, obs, goal, method=RLPolicy.encode)
        heads[name] = s.rl.apply({"params": s32.params}, memory, mask, s32.anchors,
                                 method=RLPolicy.heads)[0]
    assert not np.array_equal(np.asarray(heads["xla"].mean), np.asarray(heads["flax"].mean))
    for name in ("xla", "pallas"):
        np.testing.assert_allclose(np.asarray(heads[name].mean),
                                   np.asarray(heads["flax"].mean), atol=1e-4, err_msg=name)
    with pytest.raises(ConfigError, match="bfloat16"):
        finetune.Setup(dataclasses.replace(cfg32, attention="cudnn"))
    # memory_multiple=: masked padding tokens in the rollout's memory, the same heads (the
    # default static_mask drops them: padding needs it off)
    sp = finetune.Setup(dataclasses.replace(cfg32, memory_multiple=16, static_mask=False))
    assert sp.model_cfg.memory_multiple == 16 and s32.model_cfg.memory_multiple == 1
    memory, mask = sp.rl.apply({"params": s32.params}, obs, goal, method=RLPolicy.encode)
    assert memory.shape[1] % 16 == 0 and not np.asarray(mask[:, -1]).any()
    gp = sp.rl.apply({"params": s32.params}, memory, mask, s32.anchors, method=RLPolicy.heads)
    np.testing.assert_allclose(np.asarray(gp[0].mean), np.asarray(g32.mean), atol=1e-4)
    np.testing.assert_allclose(np.asarray(gp[2]), np.asarray(out["f32"][3]), atol=1e-4)
    with pytest.raises(ConfigError, match="memory_multiple"):
        finetune.Setup(dataclasses.replace(cfg32, memory_multiple=-2))
    # attention_bias=outputs: the key bias dropped, the value bias on the outputs (the
    # export's parameters), the same heads; a bad value is refused before any compile
    sb = finetune.Setup(dataclasses.replace(cfg32, attention_bias="outputs"))
    assert sb.model_cfg.attention_bias == "outputs" and s32.model_cfg.attention_bias == "keys"
    memory, mask = sb.rl.apply({"params": s32.params}, obs, goal, method=RLPolicy.encode)
    gb = sb.rl.apply({"params": s32.params}, memory, mask, s32.anchors, method=RLPolicy.heads)
    np.testing.assert_allclose(np.asarray(gb[0].mean), np.asarray(g32.mean), atol=1e-4)
    with pytest.raises(ConfigError, match="attention_bias"):
        finetune.Setup(dataclasses.replace(cfg32, attention_bias="tokens"))


def test_static_mask_keeps_the_actions_and_the_update(exported, tmp_path):
    """``static_mask``: the goal mode is fixed (both), so every memory token is a key; the
    policy step stores no mask and the decoder attends without one: the same action and
    value, and the same parameters after an update of one rollout, as with the memory and
    mask as encoded (static_mask=false). With padding it is refused."""
    from s2e_jax.models.inference import model_obs
    from s2e_jax.models.rl import RLPolicy

    cfg = dataclasses.replace(_cfg(exported[0], tmp_path, 1), static_mask=False)
    fixed = dataclasses.replace(cfg, static_mask=True)
    assert finetune.FinetuneConfig().static_mask     # the default
    s0, s1 = finetune.Setup(cfg), finetune.Setup(fixed)
    ts, env = finetune.init_state(cfg, s0)
    obs = model_obs({k: v for k, v in env.obs.items() if k != "depth"}, cfg.spacing)
    memory, mask = s0.rl.apply({"params": ts.params}, obs, jp.full((cfg.envs,), 3),
                               method=RLPolicy.encode)
    key = jax.random.PRNGKey(1)
    a0 = finetune._act(s0, ts.params, obs, memory, mask, key, cfg)
    a1 = finetune._act(s1, ts.params, obs, memory, mask, key, fixed)
    assert a1.mask is None and np.asarray(a0.mask).all()
    for k in ("waypoints", "logp", "value"):
        np.testing.assert_allclose(np.asarray(getattr(a1, k)), np.asarray(getattr(a0, k)),
                                   rtol=1e-5, atol=1e-6, err_msg=k)
    _, flat, _, (_, k_perm) = jax.jit(lambda t, e: finetune.rollout(cfg, s0, t, e))(ts, env)
    traj, adv, ret = flat
    p0 = jax.jit(lambda t, f, k: finetune.update(cfg, s0, t, f, k))(ts, flat, k_perm)[0]
    p1 = jax.jit(lambda t, f, k: finetune.update(fixed, s1, t, f, k))(
        ts, (traj.replace(mask=None), adv, ret), k_perm)[0]
    for x, y in zip(jax.tree.leaves(p0), jax.tree.leaves(p1), strict=True):
        np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-5, atol=1e-6)
    with pytest.raises(ConfigError, match="static_mask"):
        finetune.Setup(dataclasses.replace(fixed, memory_multiple=16))


def test_worlds_see_new_layouts_deterministically(exported, tmp_path):
    """The auto-reset cache is refreshed from (seed, iteration): new layouts at every
    iteration, the same ones for the same seed, none on the off-iterations of refresh_every."""
    cfg = _cfg(exported[0], tmp_path, 1)
    s = finetune.Setup(cfg)
    ts, env = finetune.init_state(cfg, s)
    refresh = jax.jit(lambda c, t, e: finetune.refresh_layouts(c, s, t, e), static_argnums=0)

    def cached_goals(c, it):
        e = refresh(c, ts.replace(iteration=jp.asarray(it, jp.int32)), env)
        return np.asarray(e.info["first"][2]["layout"].goal), np.asarray(e.info["cache_fresh"])

    first = np.asarray(env.info["first"][2]["layout"].goal)
    g0, fresh0 = cached_goals(cfg, 0)
    g1, _ = cached_goals(cfg, 1)
    assert fresh0.all() and not np.allclose(g0, first) and not np.allclose(g0, g1)
    np.testing.assert_array_equal(cached_goals(cfg, 1)[0], g1)              # deterministic
    other = dataclasses.replace(cfg, seed=cfg.seed + 1)
    assert not np.allclose(cached_goals(other, 1)[0], g1)
    every2 = dataclasses.replace(cfg, refresh_every=2)
    g, fresh = cached_goals(every2, 1)
    np.testing.assert_array_equal(g, first)
    assert not fresh.any()
    np.testing.assert_array_equal(cached_goals(every2, 2)[0], cached_goals(cfg, 2)[0])


def test_non_finite_minibatches_are_skipped_and_counted(exported, tmp_path):
    """A minibatch whose loss or gradient is not finite leaves parameters, Adam moments and
    the learning rate as they were and is counted; the finite ones still update."""
    cfg = _cfg(exported[0], tmp_path, 1)
    s = finetune.Setup(cfg)
    ts, env = finetune.init_state(cfg, s)
    _, flat, _, (_, k_perm) = jax.jit(lambda t, e: finetune.rollout(cfg, s, t, e))(ts, env)
    update = jax.jit(lambda t, f, k: finetune.update(cfg, s, t, f, k))
    total = cfg.ppo.epochs * (cfg.envs * cfg.ppo.horizon // cfg.ppo.minibatch)
    traj, adv, ret = flat
    # every advantage NaN: every update skipped, the state bitwise as it was
    params, opt, lr, m = update(ts, (traj, jp.full_like(adv, jp.nan), ret), k_perm)
    assert int(m["ppo/skipped_updates"]) == total and float(lr) == float(ts.lr)
    for x, y in zip(jax.tree.leaves((ts.params, ts.opt_state)), jax.tree.leaves((params, opt)),
                    strict=True):
        assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
    # one NaN sample: only the minibatches that hold it are skipped
    params, _, _, m = update(ts, (traj, adv.at[0].set(jp.nan), ret), k_perm)
    assert int(m["ppo/skipped_updates"]) == cfg.ppo.epochs        # once per epoch
    assert np.isfinite(float(m["ppo/loss"]))
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(params))


def test_auto_attention_is_pallas_on_a_gpu(monkeypatch):
    """``finetune.attention=auto`` (the default): our one-tile Pallas kernel on a single
    GPU, XLA's on this CPU (Pallas' interpreter is slow) and on several GPUs (XLA does not
    partition a Pallas call); a named kernel is itself."""
    assert finetune.FinetuneConfig().attention == "auto"
    assert finetune.resolve_attention("auto") == "xla"
    monkeypatch.setattr(finetune.jax, "default_backend", lambda: "gpu")
    monkeypatch.setattr(finetune.jax, "device_count", lambda: 1)
    assert finetune.resolve_attention("auto") == "pallas_block"
    assert finetune.resolve_attention("flax") == "flax"
    monkeypatch.setattr(finetune.jax, "device_count", lambda: 4)
    assert finetune.resolve_attention("auto") == "xla"


def test_pallas_block_update_lowers_for_triton(exported, tmp_path, cuda_export):
    """The RAM-PPO update with ``attention=pallas_block`` exported for CUDA on this CPU: every
    decoder attention runs our kernel. Tiny (2 decoder layers, each a self-attention, the
    base cross-attention and the RAM cross-attention): 6 forward kernels; 4 backward, as
    layer 0's self- and base cross-attention see only frozen inputs (anchors, memory), one
    of them (layer 1's base cross-attention: frozen keys and values of the memory, queries
    that depend on layer 0's RAM branch) the query-only kernel."""
    import re

    cfg = dataclasses.replace(_cfg(exported[0], tmp_path, 1), attention="pallas_block",
                              static_mask=True)
    s = finetune.Setup(cfg)
    ts, env = jax.eval_shape(lambda: finetune.init_state(cfg, s))
    _, flat, _, (_, k_perm) = jax.eval_shape(lambda t, e: finetune.rollout(cfg, s, t, e),
                                             ts, env)
    text = cuda_export(lambda t, f, k: finetune.update(cfg, s, t, f, k), ts, flat, k_perm)
    names = re.findall(r'name = "(block_attention_\w+)"', text)
    assert sorted(names) == (["block_attention_backward"] * 3
                             + ["block_attention_backward_query"]
                             + ["block_attention_forward"] * 6)
