"""experiments/main_table.py on hand-made episode files: the paired counts, McNemar p and
Wilson interval by hand, and clear errors for a file that does not match."""

from __future__ import annotations

import gzip
import json

import pytest

from experiments import main_table


def _write(path, ctrl_success: dict, tasks=("empty", "both"), routes=4, gz=False):
    lines = []
    for ctrl, succ in ctrl_success.items():
        for i, (t, r) in enumerate((t, r) for t in tasks for r in range(routes)):
            lines.append(json.dumps({"controller": ctrl, "suite": "navbench-mjx-v1", "task": t,
                                     "scene": 0, "route": r, "success": float(succ[i]),
                                     "collisions": float(i % 2), "spl": 0.5 * succ[i]}))
    text = "\n".join(lines) + "\n"
    if gz:
        with gzip.open(path, "wt") as f:
            f.write(text)
    else:
        path.write_text(text)
    return str(path)


def test_table_by_hand(tmp_path, capsys):
    # 8 episodes: bc wins 2 (empty 0, 1); full wins those and 3 more (empty 2, both 0, 1)
    bc = _write(tmp_path / "bc.jsonl", {"bc": [1, 1, 0, 0, 0, 0, 0, 0], "straight": [1] * 8})
    full = _write(tmp_path / "full.jsonl.gz", {"full": [1, 1, 1, 0, 1, 1, 0, 0]}, gz=True)
    main_table.main([f"bc={bc}:bc", f"full={full}", f"straight={bc}:straight",
                     f"out={tmp_path / 't.md'}"])
    text = (tmp_path / "t.md").read_text()
    assert text in capsys.readouterr().out
    rows = {r.split("|")[1].strip(): [c.strip() for c in r.split("|")[2:-1]]
            for r in text.splitlines() if r.startswith("| S2E") or r.startswith("| straight")}
    # full vs bc: 3 won, 0 lost; exact McNemar p = 2 * 0.5^3 = 0.25
    assert rows["S2E-Full (BC + RAM-PPO)"][4] == "3 / 0 (0.25)"
    assert rows["S2E-Full (BC + RAM-PPO)"][0] == "0.75 / 0.50"      # empty SR 3/4, CT 2/4
    assert rows["S2E-Full (BC + RAM-PPO)"][1] == "0.50 / 0.50"
    # bc all SR 2/8, Wilson by hand: centre (0.25 + 1.96^2/16) / (1 + 1.96^2/8) = 0.331,
    # half-width 0.260 -> [0.071, 0.591]; straight 6 / 0 -> p = 2 * 0.5^6 = 0.031
    assert rows["S2E-BC"][2] == "0.250 [0.07, 0.59]" and rows["S2E-BC"][4] == ""
    assert rows["straight to goal"][4] == "6 / 0 (0.031)"


def test_errors_name_the_file(tmp_path):
    bc = _write(tmp_path / "bc.jsonl", {"bc": [1, 0, 0, 0, 0, 0, 0, 0], "x": [0] * 8})
    short = _write(tmp_path / "short.jsonl", {"full": [1, 0]}, tasks=("empty",), routes=2)
    with pytest.raises(SystemExit, match="name one as FILE:CONTROLLER"):
        main_table.main([f"bc={bc}"])
    with pytest.raises(SystemExit, match="no controller 'y'"):
        main_table.main([f"bc={bc}:y"])
    with pytest.raises(SystemExit, match="not the same suite"):
        main_table.main([f"bc={bc}:bc", f"full={short}"])
    with pytest.raises(SystemExit, match="baseline='sft'"):
        main_table.main([f"bc={bc}:bc", "baseline=sft"])
