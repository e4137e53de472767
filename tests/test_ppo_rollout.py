"""The RAM-PPO rollout's feature cache and ``s2e bench ppo`` at a tiny size (apart from
test_finetune.py so that pytest-xdist can run them beside it)."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from s2e_jax import finetune

pytestmark = pytest.mark.slow   # job-level: `make test-fast` skips this file


def _cfg(policy, out, iterations):
    base = finetune.presets()["tiny"]
    return dataclasses.replace(base, policy=policy, scratch=False, mode="ram", out_dir=str(out),
                               iterations=iterations, checkpoint_every=1)


def test_cached_past_frame_features_give_the_same_rollout(exported, tmp_path):
    """The rollout's feature cache (the CNN sees the current frame and the goal image only,
    the past frames' features are carried and shifted like the env's frame history, a
    restarted world's past is its first frame) gives the rollout of the full encode, across
    episode restarts, up to float rounding."""
    base = _cfg(exported[0], tmp_path, 1)
    cfg = dataclasses.replace(base, env=dataclasses.replace(base.env, episode_steps=3),
                              ppo=dataclasses.replace(base.ppo, horizon=7, minibatch=4))
    s = finetune.Setup(cfg)
    ts, env = finetune.init_state(cfg, s)
    outs = [jax.jit(lambda t, e, c=c: finetune.rollout(c, s, t, e)[1])(ts, env)
            for c in (cfg, dataclasses.replace(cfg, cache_frames=False))]
    (tr_c, adv_c, _), (tr_f, adv_f, _) = outs
    assert float(tr_f.truncation.sum()) >= cfg.envs * 2     # every world restarted twice
    np.testing.assert_allclose(np.asarray(tr_c.memory), np.asarray(tr_f.memory),
                               rtol=1e-4, atol=1e-4)
    np.testing.assert_array_equal(np.asarray(tr_c.mode), np.asarray(tr_f.mode))
    np.testing.assert_allclose(np.asarray(tr_c.logp), np.asarray(tr_f.logp), rtol=1e-4,
                               atol=1e-3)
    np.testing.assert_allclose(np.asarray(adv_c), np.asarray(adv_f), rtol=1e-3, atol=1e-3)


def test_bench_ppo_reports_a_row(tmp_path):
    """``s2e bench ppo`` at a tiny size: one row per world count with the iteration's
    throughput, its rollout / update split, compile and setup time, and temp memory."""
    from s2e_jax import bench_ppo

    cfg = dataclasses.replace(bench_ppo.presets()["tiny"], out_dir=str(tmp_path))
    (row,) = bench_ppo.run(cfg)
    assert row["worlds"] == 4 and row["env_steps_per_s"] > 0 and "error" not in row
    assert row["rollout_s"] > 0 and row["compile_s"] > 0 and row["setup_s"] > 0
    assert row["compile_cache_hit"] in (True, False)   # the suite's cache may hold it
    assert row["rollout_s"] + row["update_s"] == pytest.approx(row["seconds_per_iteration"])
    assert row["temp_bytes_per_world"] > 0 and row["updates_per_iteration"] == 2
    assert row["static_mask"] is True and row["render_nearest"] == 8    # the defaults
    assert row["update_flops"] > 0 and row["rollout_flops"] > 0
    assert row["update_mfu"] == pytest.approx(
        row["update_flops"] / row["update_s"] / (cfg.peak_tflops * 1e12))
