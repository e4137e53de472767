"""experiments/obstacle_gap.py: the obstacle-ahead distance and the binned table by hand,
and the script end to end at a tiny size."""

from __future__ import annotations

import json
import math
import types

import numpy as np
import pytest


def _layout(box_pos, round_pos, round_radius):
    import jax.numpy as jp

    return types.SimpleNamespace(
        box_pos=jp.asarray(box_pos, jp.float32), box_yaw=jp.zeros(len(box_pos)),
        box_half=jp.full((len(box_pos), 3), 0.5), box_on=jp.ones(len(box_pos), bool),
        round_pos=jp.asarray(round_pos, jp.float32),
        round_radius=jp.asarray(round_radius, jp.float32),
        round_on=jp.ones(len(round_pos), bool))


def test_ahead_distance_by_hand():
    """A 1 m box centred 3 m ahead: its near face is 2.5 m away; a box 2 m to the side is
    outside the +-0.9 m corridor; behind the robot nothing counts; a round obstacle of
    radius 0.2 at (1.5, 0.5) is sqrt(1.5^2 + 0.5^2) - 0.2 m away and the nearer one."""
    import jax.numpy as jp

    from experiments.obstacle_gap import ahead_distance

    origin, yaw0 = jp.zeros(2), jp.float32(0.0)
    lay = _layout([[3.0, 0.0], [3.0, 2.0]], [[-5.0, 5.0]], [0.2])
    assert float(ahead_distance(lay, origin, yaw0)) == pytest.approx(2.5)
    assert math.isinf(float(ahead_distance(lay, origin, jp.float32(math.pi))))
    # robot turned to face the side box (at 90 degrees): 2 m to its centre, 1.5 m to its face
    assert float(ahead_distance(lay, jp.asarray([3.0, 0.0]), jp.float32(math.pi / 2))) \
        == pytest.approx(1.5)
    lay = _layout([[3.0, 0.0]], [[1.5, 0.5]], [0.2])
    assert float(ahead_distance(lay, origin, yaw0)) == pytest.approx(math.hypot(1.5, 0.5) - 0.2,
                                                                      rel=1e-5)


def test_gap_table_by_hand():
    """Three live steps and one finished: two 1.5 m from an obstacle (the expert swerves
    left 0.6 m, the policy 0.4 m left on one, 0.2 m right on the other), one with nothing
    ahead; the finished step is left out."""
    from experiments.obstacle_gap import gap_table

    out = dict(exp=np.array([[[2.0, 0.6], [2.0, 0.6], [2.0, 0.0], [9.0, 9.0]]]),
               pol=np.array([[[2.5, 0.4], [2.5, -0.2], [2.5, 0.0], [9.0, 9.0]]]),
               ahead=np.array([[1.5, 1.5, np.inf, 1.5]]),
               alive=np.array([[True, True, True, False]]),
               best_gap=np.array([[0.1, 0.3, 0.0, 5.0]]), q_best=np.array([[0.2, 0.4, 1.0, 0.0]]),
               q_max=np.array([[0.6, 0.6, 1.0, 0.0]]))
    rows = gap_table(out, "expert")
    assert len(rows) == 2
    cells = [c.strip() for c in rows[0].split("|")[1:-1]]
    assert cells[:3] == ["expert", "1-2", "2"]
    assert float(cells[3]) == pytest.approx(0.6) and float(cells[4]) == pytest.approx(0.3)
    assert cells[5] == "0.50 (2)"                       # the left swerve agrees, the right not
    gap = (math.hypot(0.5, 0.2) + math.hypot(0.5, 0.8)) / 2
    assert float(cells[6]) == pytest.approx(gap, abs=0.006)
    assert [float(c) for c in cells[7:]] == pytest.approx([2.0, 2.5, 0.2, 0.3, 0.6])
    none = [c.strip() for c in rows[1].split("|")[1:-1]]
    assert none[1:3] == ["none ahead", "1"] and none[5] == "nan (0)"


@pytest.mark.slow
def test_obstacle_gap_runs_on_the_suite(exported, tmp_path):
    """End to end at a tiny size: the table with its header in a run folder; with the policy
    driving (in the wide train styles with a luma floor), the script runs the same way."""
    from experiments import obstacle_gap

    path = exported[0]
    styles = {"expert": [], "policy": ["train_styles=wide", "luma_min=0.1"]}
    for drive in ("expert", "policy"):
        assert obstacle_gap.main([f"policy={path}", f"drive={drive}", "scenes=1", "steps=3",
                                  f"out_dir={tmp_path / drive}", *styles[drive]]) == 0
        (run,) = (tmp_path / drive).glob("obstacle-gap-*")
        assert json.loads((run / "config.json").read_text())["drive"] == drive
        table = (run / "gap.md").read_text()
        assert f"{drive} drives" in table
        assert ("wide train styles, obstacle luma floor 0.1" in table) == (drive == "policy")
        rows = [r for r in table.splitlines() if r.startswith(f"| {drive} |")]
        assert rows and sum(int(r.split("|")[3]) for r in rows) <= 3


def test_obstacle_gap_refuses_a_missing_policy(tmp_path, capsys):
    from experiments import obstacle_gap

    assert obstacle_gap.main([f"out_dir={tmp_path}"]) == 2
    assert "policy" in capsys.readouterr().err


@pytest.mark.parametrize("args, key", [(["split=heldout", "train_styles=wide"], "train_styles"),
                                       (["luma_min=0.7"], "scene.obstacle_luma_min")])
def test_obstacle_gap_refuses_styles_it_cannot_draw(tmp_path, capsys, args, key):
    """The held-out styles are never restyled, and the floor keeps its range: both refused
    (exit 2, the key named) before a policy is read or anything compiles."""
    from experiments import obstacle_gap

    assert obstacle_gap.main([f"policy={tmp_path / 'absent.msgpack'}", f"out_dir={tmp_path}",
                              *args]) == 2
    assert key in capsys.readouterr().err
