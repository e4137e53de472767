"""experiments/bc_vs_full.py end to end at a tiny size: one RL method, curves, NavBench-MJX."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jp
import numpy as np

from experiments import bc_vs_full
from s2e_jax import evaluate, finetune
from s2e_jax.checkpoint import export_policy
from s2e_jax.config import to_dict
from s2e_jax.models.config import named
from s2e_jax.models.policy import S2EPolicy


def test_full_from_a_bc_export_trains_evaluates_and_summarises(tmp_path):
    model = dataclasses.replace(named("tiny"), num_anchors=4)
    s = model.image_size
    obs = dict(frames=jp.zeros((1, model.context + 1, s, s, 3), jp.uint8),
               goal_point=jp.zeros((1, 2)), goal_image=jp.zeros((1, s, s, 3), jp.uint8))
    anchors = np.array([[4.0, 0.0], [3.0, 2.0], [3.0, -2.0], [1.0, 0.0]], np.float32)
    params = S2EPolicy(model).init(jax.random.PRNGKey(3), obs, anchors, jp.array([3]))["params"]
    policy = export_policy(tmp_path / "bc.msgpack",
                           {"params": jax.device_get(params), "anchors": anchors},
                           {"model": to_dict(model), "step": 0})
    tiny = finetune.presets()["tiny"]
    cfg = dataclasses.replace(
        bc_vs_full.presets()["default"], out_dir=str(tmp_path / "runs"), policy=str(policy),
        methods=("full",), minutes=1e-6,           # the time box ends it after iteration 1
        finetune=dataclasses.replace(bc_vs_full.presets()["default"].finetune, envs=4,
                                     ppo=dataclasses.replace(tiny.ppo, minibatches=2,
                                                             reward_scale=0.01)),
        eval=dataclasses.replace(evaluate.presets()["tiny"], references=("expert",),
                                 plots_per_task=0))
    assert cfg.finetune.init_log_std == -2.0          # the experiment's measured default
    results = bc_vs_full.run(cfg)
    assert set(results) == {"bc", "full", "expert"}
    (root,) = (tmp_path / "runs").iterdir()
    (run,) = [p for p in root.iterdir() if p.name.startswith("full-")]
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1]
    assert (root / "curves.png").stat().st_size > 0
    summary = (root / "summary.md").read_text()
    assert "full" in summary and "bc" in summary
