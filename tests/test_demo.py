"""The README's main job end to end at a tiny size."""

from __future__ import annotations

import dataclasses
import json

import pytest

from s2e_jax import demo

pytestmark = pytest.mark.slow   # job-level: `make test-fast` skips this file


def test_demo_tiny_end_to_end(tmp_path):
    cfg = dataclasses.replace(demo.presets()["tiny"], out_dir=str(tmp_path))
    results = demo.run(cfg)
    assert set(results) == {"bc", "expert", "full"}
    (run_dir,) = tmp_path.iterdir()
    table = (run_dir / "results.md").read_text()
    assert "### empty (wheeled)" in table and "| bc | 2 |" in table and "| expert | 2 |" in table
    saved = json.loads((run_dir / "results.json").read_text())
    rc = saved["closed_loop"]["bc"]["wheeled"]["empty"]["route_completion"]
    assert 0.0 <= rc["lo"] <= rc["mean"] <= rc["hi"] <= 1.0
    assert (run_dir / "data" / "sim" / "MANIFEST.json").is_file()
    assert list(run_dir.glob("pretrain-*/checkpoints"))
    assert list(run_dir.glob("finetune-*/checkpoints"))
    assert "| full | 2 |" in table
    assert (run_dir / "rollout_empty_bc.mp4").stat().st_size > 0
    assert (run_dir / "sr.png").stat().st_size > 1000
    assert (run_dir / "topdown_empty_expert.png").stat().st_size > 1000


def test_results_table_says_when_rl_is_too_small_to_show():
    import dataclasses

    from s2e_jax import demo

    base = demo.presets()["default"]
    results = {"bc": {"wheeled": {}}}
    say = "RL cannot move the success rate measurably"
    assert say in demo.results_table(results, base, {})
    for iters in (0, demo.SMALL_RL):
        cfg = dataclasses.replace(base, finetune=dataclasses.replace(base.finetune,
                                                                     iterations=iters))
        assert say not in demo.results_table(results, cfg, {})
