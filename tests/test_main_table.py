"""experiments/main_table.py on hand-made episode files: the paired counts, McNemar p and
Wilson interval by hand, and clear errors for a file that does not match."""

from __future__ import annotations

import gzip
import json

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
    assert main_table.main([f"methods=bc={bc}:bc,full={full}", f"methods=straight={bc}:straight",
                            f"out={tmp_path / 't.md'}", f"out_dir={tmp_path / 'runs'}"]) == 0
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


def test_errors_name_the_file(tmp_path, capsys):
    bc = _write(tmp_path / "bc.jsonl", {"bc": [1, 0, 0, 0, 0, 0, 0, 0], "x": [0] * 8})
    short = _write(tmp_path / "short.jsonl", {"full": [1, 0]}, tasks=("empty",), routes=2)
    runs = f"out_dir={tmp_path / 'runs'}"
    for args, msg in (([f"methods=bc={bc}"], "name one as FILE:CONTROLLER"),
                      ([f"methods=bc={bc}:y"], "no controller 'y'"),
                      ([f"methods=bc={bc}:bc,full={short}"], "not the same suite"),
                      ([f"methods=bc={bc}:bc", "baseline=sft"], "baseline='sft'"),
                      ([], "methods: give")):
        assert main_table.main([*args, runs]) == 2
        err = capsys.readouterr().err
        assert msg in err, err
    assert not (tmp_path / "runs").exists()          # refused before a run folder exists
