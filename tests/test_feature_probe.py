"""experiments/feature_probe.py: the AUC and the ridge probe by hand and against closed
forms, the config errors, and the script end to end at a tiny size."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest


def test_auc_by_hand():
    """Positives 0.35 / 0.8 against negatives 0.1 / 0.4: 3 of the 4 pairs ordered -> 0.75;
    a tie counts half; one class only -> nan."""
    from experiments.feature_probe import auc

    assert auc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([0, 0, 1, 1])) == pytest.approx(0.75)
    assert auc(np.array([1.0, 1.0]), np.array([1, 0])) == pytest.approx(0.5)
    assert auc(np.array([0.3, 0.2, 0.1]), np.array([1, 0, 0])) == pytest.approx(1.0)
    assert math.isnan(auc(np.array([0.1, 0.2]), np.array([1, 1])))


def test_ridge_fit_against_closed_forms():
    """Penalty near 0 with more samples than features: the least-squares fit on the
    standardised features with an intercept (numpy lstsq); more features than samples: the
    dual solve equals the primal (D x D) ridge solution."""
    from experiments.feature_probe import ridge_fit

    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 4)) * [1.0, 3.0, 0.5, 2.0] + [0.0, 1.0, -2.0, 5.0]
    y = (x[:, 0] + 0.3 * rng.normal(size=50) > 0).astype(float)
    q = rng.normal(size=(7, 4))
    z = (x - x.mean(0)) / (x.std(0) + 1e-6)
    coef = np.linalg.lstsq(np.c_[z, np.ones(50)], y, rcond=None)[0]
    ols = ((q - x.mean(0)) / (x.std(0) + 1e-6)) @ coef[:4]        # the intercept shifts all
    got = ridge_fit(x, y, 1e-12)(q)
    np.testing.assert_allclose(got - got.mean(), ols - ols.mean(), atol=1e-8)
    xw = rng.normal(size=(6, 20))
    yw = np.array([0, 1, 1, 0, 1, 0], float)
    zw = (xw - xw.mean(0)) / (xw.std(0) + 1e-6)
    w = np.linalg.solve(zw.T @ zw + 0.5 * 6 * np.eye(20), zw.T @ (yw - yw.mean()))
    qw = rng.normal(size=(3, 20))
    np.testing.assert_allclose(ridge_fit(xw, yw, 0.5)(qw),
                               ((qw - xw.mean(0)) / (xw.std(0) + 1e-6)) @ w, rtol=1e-8)


def test_probe_reads_a_signal_and_not_noise():
    """A feature that carries the label (plus noise) scores AUC near 1 on both test sets; a
    feature of pure noise near 0.5; the penalty is one of the grid."""
    from experiments.feature_probe import PENALTIES, probe

    rng = np.random.default_rng(1)
    n = 4000
    y = rng.random(n) < 0.3
    episode = np.repeat(np.arange(40), n // 40)
    signal = np.c_[y + 0.3 * rng.normal(size=n), rng.normal(size=(n, 5))]
    noise = rng.normal(size=(n, 6))
    odd = episode % 2 == 1
    for x, lo, hi in ((signal, 0.97, 1.0), (noise, 0.4, 0.6)):
        r = probe(x, y, episode, {"a": (x[odd], y[odd]), "b": (x[odd][::-1], y[odd][::-1])})
        assert r["penalty"] in PENALTIES
        assert lo <= r["a"] <= hi and r["a"] == pytest.approx(r["b"])


@pytest.mark.parametrize("args, key", [([], "policy"), (["tasks=obstacle,stairs"], "tasks"),
                                       (["near=0"], "near")])
def test_feature_probe_refuses_bad_input(tmp_path, capsys, args, key):
    """Exit 2 with the key named, before a policy is read or anything compiles."""
    from experiments import feature_probe

    pol = [] if key == "policy" else [f"policy={tmp_path / 'absent.msgpack'}"]
    assert feature_probe.main([f"out_dir={tmp_path}", *pol, *args]) == 2
    assert key in capsys.readouterr().err


@pytest.mark.slow
def test_feature_probe_runs_on_the_suite(exported, tmp_path):
    """End to end at a tiny size: one row per feature set, with the dims of each (the tiny
    model's 8 x 8 grid of its encoder's channels; 16 x 16 x 3 pixels, 16 x 16 depth)."""
    from experiments import feature_probe
    from s2e_jax.models.config import named

    assert feature_probe.main([f"policy={exported[0]}", "scenes=1", "steps=3",
                               f"out_dir={tmp_path}", "train_styles=wide"]) == 0
    (run,) = tmp_path.glob("feature-probe-*")
    assert json.loads((run / "config.json").read_text())["train_styles"] == "wide"
    table = (run / "probe.md").read_text()
    assert "2 episodes, the expert drives" in table and "train styles wide: 6 steps" in table
    rows = {r.split("|")[1].strip(): r.split("|")[2].strip() for r in table.splitlines()
            if r.startswith("| ") and not r.startswith("| features")}
    m = named("tiny")
    from s2e_jax.models.efficientnet import packaged_weights

    effnet = {"imagenet s8", "imagenet s16"} if packaged_weights() else set()
    assert set(rows) == {"policy", "random init", "pixels", "depth"} | effnet
    assert int(rows["policy"]) == int(rows["random init"]) == m.cnn_widths[-1] * m.patch_grid**2
    assert int(rows["pixels"]) == 16 * 16 * 3 and int(rows["depth"]) == 16 * 16
    if effnet:           # 16 x 16 frames: a 2 x 2 map of 40 channels, 1 x 1 of 112
        assert (int(rows["imagenet s8"]), int(rows["imagenet s16"])) == (4 * 40, 112)
