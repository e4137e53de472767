"""experiments/bc_vs_full.py end to end at a tiny size: one RL method, curves, NavBench-MJX;
experiments/mixture_stats.py on a hand-made mixture; experiments/ram_gate_stats.py."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from experiments import bc_vs_full
from s2e_jax import evaluate, finetune

pytestmark = pytest.mark.slow   # job-level: `make test-fast` skips this file


def test_full_from_a_bc_export_trains_evaluates_and_summarises(exported, tmp_path):
    policy, _ = exported
    tiny = finetune.presets()["tiny"]
    base = bc_vs_full.presets()["default"]
    cfg = dataclasses.replace(
        base, out_dir=str(tmp_path / "runs"), policy=str(policy),
        methods=("full",), minutes=1e-6,           # the time box ends it after iteration 1
        finetune=dataclasses.replace(base.finetune, envs=4,
                                     # 2-step episodes: every world finishes episodes
                                     env=dataclasses.replace(base.finetune.env,
                                                             episode_steps=2),
                                     ppo=dataclasses.replace(tiny.ppo, minibatches=2,
                                                             reward_scale=0.01)),
        eval=dataclasses.replace(evaluate.presets()["tiny"], references=("expert",),
                                 plots_per_task=0))
    assert cfg.finetune.init_log_std == -2.0          # the experiment's measured defaults
    assert base.finetune.env.task == "mixed"
    results = bc_vs_full.run(cfg)
    assert set(results) == {"bc", "full", "expert"}
    (root,) = (tmp_path / "runs").iterdir()
    (run,) = [p for p in root.iterdir() if p.name.startswith("full-")]
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1]
    # mixed tasks: per-task episode counts and success rates add up to the overall ones
    r = rows[0]
    tasks = ("empty", "obstacle", "pedestrian", "both")
    assert r["episodes"] >= 4 and sum(r[f"episodes_{t}"] for t in tasks) == r["episodes"]
    successes = sum(r[f"episode/success_{t}"] * r[f"episodes_{t}"] for t in tasks)
    assert abs(successes - r["episode/success"] * max(r["episodes"], 1)) < 1e-4
    assert (root / "curves.png").stat().st_size > 0
    assert (root / "curves_tasks.png").stat().st_size > 0
    summary = (root / "summary.md").read_text()
    assert "| S2E-Full (BC + RAM-PPO) |" in summary and "| S2E-BC |" in summary
    # the second table: the policies (not the references) with drawn actions
    drawn = summary.split("Drawn actions")[1]
    assert "| S2E-Full (BC + RAM-PPO) |" in drawn and "Expert" not in drawn
    assert "not run" not in drawn
    # the third table: the same episodes in the train styles, paired against BC
    train = summary.split("Train styles")[1]
    assert "| S2E-Full (BC + RAM-PPO) |" in train and "Expert" not in train
    assert "- full: SR" in train and "p = " in train
    (ev,) = [p for p in root.iterdir() if p.name.startswith("navbench-sampled")]
    assert "draw from their mixture" in (ev / "results.md").read_text()
    # what the run's RAM branches add (experiments/ram_gate_stats.py) on one rollout
    from experiments import ram_gate_stats

    layers, head = ram_gate_stats.stats(str(run), envs=4)
    assert [r["layer"] for r in layers] == [0, 1]                 # tiny: 2 decoder layers
    for r in layers:
        assert r["|W_out|"] > 0 and r["|r|/|c|"] > 0              # one iteration moved them
        assert 0 <= r["shared(r)"] <= 1 + 1e-9 and 0 < r["H_att/log N"] <= 1 + 1e-6
    assert head["attention recomputation error (check)"] < 1e-4
    assert head["KL(q_RAM || q_BC)"] >= -1e-9 and 0 <= head["argmax agrees"] <= 1
    assert "| policy head" in ram_gate_stats.table(layers, head)


def test_ram_gate_stats_refuses_an_unknown_split():
    from experiments import ram_gate_stats
    from s2e_jax.config import ConfigError

    with pytest.raises(ConfigError, match="split='val'"):
        ram_gate_stats.run(ram_gate_stats.RamGateStatsConfig(run="rl.msgpack", split="val"))


def test_shared_fraction_by_hand():
    from experiments.ram_gate_stats import _shared

    same = np.ones((2, 3, 4))                      # every query alike: all of it shared
    assert _shared(same) == pytest.approx(1.0)
    opposite = np.stack([np.ones((2, 4)), -np.ones((2, 4))], 1)   # mean over M is zero
    assert _shared(opposite) == pytest.approx(0.0)
    mixed = np.stack([np.array([[2.0, 0.0]]), np.array([[0.0, 0.0]])], 1)  # mean (1, 0)
    assert _shared(mixed) == pytest.approx(2 * 1.0 / 4.0)


def test_mixture_stats_by_hand():
    """experiments/mixture_stats.py on a two-mode mixture of one waypoint: weights 0.75 /
    0.25, last waypoints (shape x scale x spacing) at (2, 0) and (2, 1.5) m."""
    import math

    import numpy as np

    from experiments.mixture_stats import mixture_stats
    from s2e_jax.distributions import GMM

    gmm = GMM(logits=np.log([[0.75, 0.25]]), mean=np.array([[[[4.0, 0.0]], [[2.0, 1.5]]]]),
              log_std=np.log(np.full((1, 2, 1, 2), 0.2)), rho=np.zeros((1, 2, 1)))
    scale = np.array([[1.0, 2.0]])                               # mode 0: 4 x 1 x 0.5 = 2 m
    stats, mode, last = mixture_stats(gmm, scale, 0.5, ref_mode=np.array([1]),
                                      ref_last=np.array([[2.0, 1.5]]))
    assert mode.tolist() == [0]
    np.testing.assert_allclose(last, [[2.0, 0.0]])
    assert stats["q_max"][0] == pytest.approx(0.75)
    assert stats["H_mode"][0] == pytest.approx(-(0.75 * math.log(0.75) + 0.25 * math.log(0.25)))
    assert stats["sigma"][0] == pytest.approx(0.2 * 1.0 * 0.5)
    assert stats["length"][0] == pytest.approx(2.0)
    assert stats["spread"][0] == pytest.approx(0.25 * 1.5)
    assert stats["agree"][0] == 0.0 and stats["shift"][0] == pytest.approx(1.5)


def test_mixture_stats_runs_on_the_suite(exported, tmp_path):
    """The script end to end at a tiny size: a row per policy, step count and task, the
    second policy compared with the first, and the goal-distance table, in a run folder."""
    from experiments import mixture_stats
    from experiments.mixture_stats import COLUMNS

    path = exported[0]
    # rl_modes=base reaches the drivers; BC policies (these) keep their own mode weights
    assert mixture_stats.main([f"policy=a={path},b={path}", "steps=0,2", "scenes=1",
                               "routes=1", "rl_modes=base", f"out_dir={tmp_path}"]) == 0
    (run,) = tmp_path.glob("mixture-stats-*")
    config = json.loads((run / "config.json").read_text())
    assert config["steps"] == [0, 2] and config["rl_modes"] == "base"
    table = (run / "stats.md").read_text()
    rows = [r for r in table.splitlines() if r.startswith("| a |") or r.startswith("| b |")]
    per_task = [r for r in rows if r.count("|") == 5 + len(COLUMNS)]
    assert len(per_task) == 2 * 2 * 4
    # the same policy twice: the argmax modes agree everywhere, the trajectories coincide
    b0 = [r.split("|") for r in per_task if r.startswith("| b | 0 |")]
    assert all(float(c[-3]) == 1.0 and float(c[-2]) == 0.0 for c in b0)
    assert "goal distance (m)" in table
