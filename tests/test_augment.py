"""Photometric augmentation of BC batches (s2e_jax/augment.py) on hand-derived cases."""

from __future__ import annotations

import jax
import jax.numpy as jp
import numpy as np
import pytest

from s2e_jax import augment


def _params(b=1, hue=0.0, saturation=1.0, contrast=1.0, gain=(1.0, 1.0, 1.0), brightness=0.0):
    return dict(hue=jp.full(b, hue), saturation=jp.full(b, saturation),
                contrast=jp.full(b, contrast), gain=jp.tile(jp.asarray(gain), (b, 1)),
                brightness=jp.full(b, brightness))


def _img(*pixels):
    return jp.asarray(np.array(pixels, np.uint8).reshape(1, 1, len(pixels), 3))


def test_strength_zero_is_the_identity():
    rng = np.random.default_rng(0)
    batch = dict(frames=jp.asarray(rng.integers(0, 256, (3, 4, 8, 8, 3), dtype=np.uint8)),
                 goal_image=jp.asarray(rng.integers(0, 256, (3, 8, 8, 3), dtype=np.uint8)),
                 waypoints=jp.zeros((3, 10, 2)))
    out = augment.augment_batch(jax.random.PRNGKey(1), batch, 0.0)
    for k in batch:
        np.testing.assert_array_equal(np.asarray(out[k]), np.asarray(batch[k]), err_msg=k)


def test_hue_by_a_third_turn_cycles_the_channels():
    # a rotation by 2 pi / 3 about (1, 1, 1) maps the red axis on the green, green on blue
    out = augment.apply_color(_img((255, 0, 0), (0, 255, 0), (0, 0, 255), (200, 50, 10)),
                              _params(hue=2 * np.pi / 3))
    np.testing.assert_array_equal(np.asarray(out).reshape(-1, 3),
                                  [[0, 255, 0], [0, 0, 255], [255, 0, 0], [10, 200, 50]])


def test_hue_and_saturation_keep_grey_and_zero_saturation_greys():
    grey = augment.apply_color(_img((90, 90, 90), (200, 200, 200)),
                               _params(hue=1.1, saturation=1.7))
    np.testing.assert_array_equal(np.asarray(grey).reshape(-1, 3), [[90] * 3, [200] * 3])
    flat = augment.apply_color(_img((30, 60, 120)), _params(saturation=0.0))
    np.testing.assert_array_equal(np.asarray(flat).reshape(-1, 3), [[70, 70, 70]])


def test_contrast_pivots_on_the_sample_mean_then_gain_and_brightness():
    # two grey pixels 0.2 and 0.6 (mean 0.4), contrast 1.5 -> 0.1 and 0.7; gains (1, 0.5, 2)
    # -> (0.1, 0.05, 0.2) / (0.7, 0.35, 1.4); + 0.12 brightness, clipped to [0, 1]
    out = augment.apply_color(_img((51, 51, 51), (153, 153, 153)),
                              _params(contrast=1.5, gain=(1.0, 0.5, 2.0), brightness=0.12))
    want = [[56, 43, 82], [209, 120, 255]]       # 255 x (0.22, 0.17, 0.32), (0.82, 0.47, 1)
    np.testing.assert_array_equal(np.asarray(out).reshape(-1, 3), want)


def test_one_transform_per_sample_shared_by_its_frames_and_goal():
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (2, 1, 6, 6, 3), dtype=np.uint8)
    batch = dict(frames=jp.asarray(np.repeat(img, 5, axis=1)), goal_image=jp.asarray(img[:, 0]))
    out = augment.augment_batch(jax.random.PRNGKey(0), batch, 0.8)
    f, g = np.asarray(out["frames"]), np.asarray(out["goal_image"])
    assert f.dtype == np.uint8 and f.shape == batch["frames"].shape
    for t in range(5):
        np.testing.assert_array_equal(f[:, t], g)              # same image, same transform
    assert not np.array_equal(f[:, 0], img[:, 0])
    # the two samples had the same pixels -> different transforms give different outputs
    same = dict(frames=jp.asarray(np.repeat(img[:1], 2, axis=0)),
                goal_image=jp.asarray(img[[0, 0], 0]))
    o2 = np.asarray(augment.augment_batch(jax.random.PRNGKey(0), same, 0.8)["frames"])
    assert not np.array_equal(o2[0], o2[1])


def test_parameter_ranges_follow_the_strength():
    p = jax.tree.map(np.asarray, augment.color_params(jax.random.PRNGKey(4), 4096, 0.4))
    assert np.abs(p["hue"]).max() <= 0.4 * np.pi and np.abs(p["hue"]).max() > 0.38 * np.pi
    for k, lim in (("saturation", 0.4), ("contrast", 0.4), ("gain", 0.2)):
        lo, hi = np.log(p[k]).min(), np.log(p[k]).max()
        assert -lim <= lo < -0.95 * lim and 0.95 * lim < hi <= lim, k
    assert p["gain"].shape == (4096, 3) and np.abs(p["brightness"]).max() <= 0.1


def test_pretrain_refuses_a_strength_outside_the_unit_interval(tmp_path):
    import dataclasses

    from s2e_jax import pretrain
    from s2e_jax.config import ConfigError

    cfg = dataclasses.replace(pretrain.presets()["tiny"], color_jitter=1.5,
                              out_dir=str(tmp_path))
    with pytest.raises(ConfigError, match="color_jitter"):
        pretrain.run(cfg)
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_the_train_step_sees_the_augmented_batch():
    """color_jitter > 0: the step's loss is the plain step's loss on the batch transformed
    with the key the step draws after the goal mask's; color_jitter = 0 leaves it alone."""
    import dataclasses

    from s2e_jax import pretrain

    cfg = pretrain.presets()["tiny"]
    m = cfg.model
    rng = np.random.default_rng(0)
    b = 4
    batch = dict(
        frames=rng.integers(0, 255, (b, m.context + 1, m.image_size, m.image_size, 3),
                            dtype=np.uint8),
        goal_point=rng.normal(size=(b, 2)).astype(np.float32),
        goal_image=rng.integers(0, 255, (b, m.image_size, m.image_size, 3), dtype=np.uint8),
        waypoints=np.cumsum(rng.normal(1.0, 0.3, (b, m.horizon, 2)), 1).astype(np.float32),
        velocity_scale=rng.uniform(0.5, 1.5, b).astype(np.float32))
    batch = {k: jp.asarray(v) for k, v in batch.items()}
    anchors = jp.asarray(rng.normal(size=(m.num_anchors, 2)) * 2, jp.float32)
    state = pretrain.init_state(cfg, anchors)
    jit = dataclasses.replace(cfg, color_jitter=0.5)
    step = jax.jit(pretrain.train_step, static_argnums=0)
    _, plain = step(cfg, state, batch, anchors)
    _, jittered = step(jit, state, batch, anchors)
    k_aug = jax.random.split(jax.random.split(state.rng)[0])[1]
    _, by_hand = step(cfg, state, augment.augment_batch(k_aug, batch, 0.5), anchors)
    assert float(jittered["loss/total"]) != float(plain["loss/total"])
    np.testing.assert_allclose(float(jittered["loss/total"]), float(by_hand["loss/total"]),
                               rtol=1e-6)
