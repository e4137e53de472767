"""experiments/paired_success.py: the exact McNemar test by hand and on episode lines."""

import json

import pytest

from experiments import paired_success as ps


def test_exact_mcnemar_by_hand():
    # 9 vs 1 discordant pairs: 2 * P(X <= 1), X ~ Bin(10, 1/2) = 2 * 11 / 1024
    assert ps.mcnemar_exact(9, 1) == pytest.approx(22 / 1024)
    assert ps.mcnemar_exact(1, 9) == ps.mcnemar_exact(9, 1)
    assert ps.mcnemar_exact(5, 5) == 1.0 and ps.mcnemar_exact(0, 0) == 1.0
    assert ps.mcnemar_exact(3, 0) == pytest.approx(2 / 8)


def test_exact_mcnemar_matches_scipy():
    from scipy import stats  # installed with jax
    for b, c in ((17, 4), (12, 7), (0, 6), (30, 18)):
        assert ps.mcnemar_exact(b, c) == pytest.approx(stats.binomtest(b, b + c, 0.5).pvalue)


def test_compare_counts_discordant_episodes(tmp_path):
    rows = []
    # empty: a and b both succeed on scene 0; only b on scene 1; obstacle: only a on scene 0
    for task, scene, sa, sb in (("empty", 0, 1, 1), ("empty", 1, 0, 1), ("obstacle", 0, 1, 0)):
        for ctrl, s in (("a", sa), ("b", sb)):
            rows.append({"controller": ctrl, "task": task, "scene": scene, "route": 0,
                         "success": float(s), "suite": "navbench-mjx-v1"})
    f = tmp_path / "episodes.jsonl"
    f.write_text("".join(json.dumps(r) + "\n" for r in rows))
    out = {r["task"]: r for r in ps.compare(ps.load([f]), "a", "b")}
    assert (out["empty"]["b only"], out["empty"]["a only"], out["empty"]["n"]) == (1, 0, 2)
    assert out["all"]["b only"] == 1 and out["all"]["a only"] == 1
    assert out["all"]["p (exact McNemar)"] == 1.0
    assert out["empty"]["SR b"] == 1.0 and out["obstacle"]["SR b"] == 0.0
    with pytest.raises(SystemExit, match="both 'a' and 'c'"):
        ps.compare(ps.load([f]), "a", "c")
    # the gzipped copy (as kept under results/) reads the same, by its name or the plain one
    import gzip

    gz = tmp_path / "kept" / "episodes.jsonl.gz"
    gz.parent.mkdir()
    gz.write_bytes(gzip.compress(f.read_bytes()))
    assert ps.load([gz]) == ps.load([f]) == ps.load([gz.parent / "episodes.jsonl"])
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"controller": "a"}\n')
    with pytest.raises(SystemExit, match="bad.jsonl:1"):
        ps.load([bad])


def test_main_writes_the_table_into_a_run_folder(tmp_path, capsys):
    rows = [{"controller": c, "task": "empty", "scene": 0, "route": 0, "success": s,
             "suite": "navbench-mjx-v1"} for c, s in (("bc", 0.0), ("full", 1.0))]
    f = tmp_path / "episodes.jsonl"
    f.write_text("".join(json.dumps(r) + "\n" for r in rows))
    runs = tmp_path / "runs"
    assert ps.main([str(f), "a=bc", "--b", "full", f"out_dir={runs}",
                    f"out={tmp_path / 'paired.md'}"]) == 0
    (run,) = runs.iterdir()
    assert json.loads((run / "config.json").read_text())["episodes"] == [str(f)]
    text = (run / "paired.md").read_text()
    assert "| all | 1 |" in text and (tmp_path / "paired.md").read_text() == text
    assert ps.main([str(f), "a=bc"]) == 2
    assert "a, b: give" in capsys.readouterr().err
