"""experiments/training_curve.py: episode-pooled training success per window, by hand."""

import gzip
import json

import pytest

from experiments import training_curve as tc
from s2e_jax.config import ConfigError


def _row(step, obstacle, empty):
    """One iteration: ``obstacle`` and ``empty`` are (episodes, successes) pairs."""
    (no, so), (ne, se) = obstacle, empty
    n = no + ne
    return {"step": step, "episodes": float(n), "episode/success": (so + se) / n if n else 0.0,
            "episodes_obstacle": float(no), "episode/success_obstacle": so / no if no else 0.0,
            "episodes_empty": float(ne), "episode/success_empty": se / ne if ne else 0.0,
            "episodes_pedestrian": 0.0, "episode/success_pedestrian": 0.0,
            "episodes_both": 0.0, "episode/success_both": 0.0,
            "episode/collisions": 1.0 if step == 1 else 0.0, "wall_s": float(step)}


def test_windows_pool_episodes_not_iterations(tmp_path):
    # iteration 1: 1 of 1 obstacle episode succeeds, 0 of 3 empty; iteration 2: 0 of 3 obstacle,
    # 2 of 2 empty; iteration 3: 1 of 4 obstacle, none empty. Pooled over 1-2: obstacle 1 / 4
    # (the mean of the iterations' rates would say 0.5), empty 2 / 5, all 3 / 9; collisions:
    # iteration 1's 4 episodes had 1 each, 4 / 9 per episode.
    rows = [_row(1, (1, 1), (3, 0)), _row(2, (3, 0), (2, 2)), _row(3, (4, 1), (0, 0))]
    f = tmp_path / "metrics.jsonl"
    f.write_text("".join(json.dumps(r) + "\n" for r in reversed(rows)) + '{"final/x": 1}\n')
    got = tc.windows(tc.load_rows(str(f)), window=2)
    assert [(lo, hi) for lo, hi, _ in got] == [(1, 2), (3, 3)]
    w = got[0][2]
    assert w["obstacle"] == pytest.approx(1 / 4) and w["n_obstacle"] == 4
    assert w["empty"] == pytest.approx(2 / 5) and w["all"] == pytest.approx(3 / 9)
    assert w["collisions"] == pytest.approx(4 / 9)
    assert got[1][2]["obstacle"] == pytest.approx(1 / 4)
    assert got[1][2]["n_empty"] == 0 and got[1][2]["empty"] != got[1][2]["empty"]  # nan
    # until= cuts the run: one window of iterations 1-2 only
    assert [(lo, hi) for lo, hi, _ in tc.windows(tc.load_rows(str(f)), 40, until=2)] == [(1, 2)]
    # the gzipped copy reads the same, by its name or the plain one
    g = tmp_path / "metrics_run.jsonl.gz"
    with gzip.open(g, "wt") as h:
        h.write(f.read_text())
    assert tc.load_rows(str(g)) == tc.load_rows(str(tmp_path / "metrics_run.jsonl"))


def test_bad_input_names_the_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        tc.load_rows(str(tmp_path / "nope.jsonl"))
    bad = tmp_path / "metrics.jsonl"
    bad.write_text('{"step": 1}\n{not json\n')
    with pytest.raises(ConfigError, match="line 2 is not JSON"):
        tc.load_rows(str(bad))
    bad.write_text('{"step": 1, "loss": 0.5}\n')
    with pytest.raises(ConfigError, match="no iteration rows"):
        tc.load_rows(str(bad))
    with pytest.raises(ConfigError, match="window"):
        tc.windows([{"step": 1}], 0)


def test_cli_writes_the_table(tmp_path, capsys):
    f = tmp_path / "run-a" / "metrics.jsonl"
    f.parent.mkdir()
    f.write_text("".join(json.dumps(_row(s, (2, 1), (2, 2))) + "\n" for s in range(1, 6)))
    out = tmp_path / "curve.md"
    assert tc.main([str(f), "window=5", f"out_dir={tmp_path}", f"out={out}"]) == 0
    text = out.read_text()
    assert "| run-a | 1-5 | 20 | 0.750 | 1.000 (10) | 0.500 (10) |" in text
    assert tc.main(["window=5"]) == 2 and "metrics" in capsys.readouterr().err
