"""experiments/cross_embodiment.py: locomotion per robot, the paired table by hand, and a tiny
run end to end on two robots."""

from __future__ import annotations

import dataclasses
import json

import pytest

from envs.locomotion import shipped_policy
from experiments import cross_embodiment as xe
from s2e_jax import evaluate
from s2e_jax.config import ConfigError


def test_locomotion_per_robot_and_legged_without_a_policy_is_refused():
    assert shipped_policy("quadruped").is_file()           # assets/locomotion/go2.msgpack
    assert evaluate.robot_locomotion("wheeled", "legged") == "ideal"
    assert evaluate.robot_locomotion("quadruped", "ideal") == "ideal"
    assert evaluate.robot_locomotion("quadruped", "auto") == "legged"
    want = "legged" if shipped_policy("humanoid").is_file() else "ideal"
    assert evaluate.robot_locomotion("humanoid", "auto") == want
    cfg = dataclasses.replace(evaluate.presets()["tiny"], robots=("quadruped", "humanoid"),
                              locomotion="legged")
    if not shipped_policy("humanoid").is_file():
        with pytest.raises(ConfigError, match="no walking policy ships for humanoid"):
            evaluate.check(cfg)
    evaluate.check(dataclasses.replace(cfg, locomotion="auto"))


def test_paired_robots_by_hand():
    """Four episodes: the quadruped wins two the wheeled robot loses, loses one it wins."""
    wins = {"wheeled": [1, 0, 0, 1], "quadruped": [1, 1, 1, 0]}
    eps = [{"controller": "bc", "robot": r, "task": "empty", "scene": i, "route": 0,
            "success": float(s)} for r, w in wins.items() for i, s in enumerate(w)]
    md = xe.paired(eps, ["bc"], ["wheeled", "quadruped"])
    rows = [r.split("|")[1:-1] for r in md.splitlines()[2:]]
    assert [c.strip() for c in rows[0]] == ["bc", "quadruped", "empty", "4", "0.50", "0.75",
                                            "2", "1", "1"]     # exact McNemar of 2 vs 1: 1.0
    assert [c.strip() for c in rows[1]][2] == "all"


def test_paired_controllers_by_hand():
    """Per robot: `rl` wins three episodes `bc` loses and loses none on the quadruped; on the
    wheeled robot they tie."""
    wins = {("bc", "wheeled"): [1, 0, 1], ("rl", "wheeled"): [1, 0, 1],
            ("bc", "quadruped"): [0, 0, 0], ("rl", "quadruped"): [1, 1, 1]}
    eps = [{"controller": c, "robot": r, "task": "both", "scene": i, "route": 0,
            "success": float(s)} for (c, r), w in wins.items() for i, s in enumerate(w)]
    md = xe.paired_controllers(eps, ["bc", "rl"], ["wheeled", "quadruped"])
    rows = [[c.strip() for c in r.split("|")[1:-1]] for r in md.splitlines()[2:]]
    assert rows[0] == ["wheeled", "rl", "both", "3", "0.67", "0.67", "0", "0", "1"]
    assert rows[2] == ["quadruped", "rl", "both", "3", "0.00", "1.00", "3", "0", "0.25"]
    assert [r[2] for r in rows] == ["both", "all", "both", "all"]   # exact: 2 / 2^3 = 0.25


@pytest.mark.slow
def test_tiny_run_on_two_robots(tmp_path):
    cfg = dataclasses.replace(xe.presets()["tiny"], out_dir=str(tmp_path),
                              robots=("wheeled", "quadruped"), locomotion="ideal",
                              references=("straight",))
    results = xe.run(cfg)
    assert set(results["straight"]) == {"wheeled", "quadruped"}
    (run,) = tmp_path.iterdir()
    md = (run / "cross_embodiment.md").read_text()
    assert "| quadruped (ideal) | straight | 2 |" in md and "### paired" in md
    assert "### paired: each controller" not in md          # one controller: nothing to pair
    eps = [json.loads(x) for x in (run / "episodes.jsonl").read_text().splitlines()]
    assert {(e["robot"], e["locomotion"]) for e in eps} == {("wheeled", "ideal"),
                                                           ("quadruped", "ideal")}
    # the table's SR is the episodes' mean
    sr = [e["success"] for e in eps if e["robot"] == "quadruped" and e["task"] == "empty"]
    assert results["straight"]["quadruped"]["empty"]["success"]["mean"] == \
        pytest.approx(sum(sr) / len(sr))
    assert results["straight"]["quadruped"]["empty"]["fell"]["mean"] == 0.0
