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


def test_endings_by_hand(tmp_path):
    """Each way an episode ends, on hand-made lines: a succeeds on both empty episodes;
    b arrives with 3 collisions on one and runs out of steps on the other; on the obstacle
    episode a leaves the sidewalk and b falls. The table comes after the McNemar one."""
    def line(ctrl, task, scene, success, arrived=0.0, offwalk=0.0, fell=0.0,
             travelled=10.0, steps=50.0):
        return {"controller": ctrl, "task": task, "scene": scene, "route": 0,
                "success": success, "arrived": arrived, "offwalk": offwalk, "fell": fell,
                "travelled": travelled, "path_len": 20.0, "steps": steps,
                "suite": "navbench-mjx-v1"}

    rows = [line("a", "empty", 0, 1.0, arrived=1.0, travelled=20.0, steps=40.0),
            line("a", "empty", 1, 1.0, arrived=1.0, travelled=20.0, steps=60.0),
            line("b", "empty", 0, 0.0, arrived=1.0, travelled=22.0, steps=70.0),
            line("b", "empty", 1, 0.0, travelled=4.0, steps=250.0),
            line("a", "obstacle", 0, 0.0, offwalk=1.0, travelled=5.0, steps=20.0),
            line("b", "obstacle", 0, 0.0, fell=1.0, travelled=2.0, steps=10.0)]
    f = tmp_path / "episodes.jsonl"
    f.write_text("".join(json.dumps(r) + "\n" for r in rows))
    out = {(r["task"], r["controller"]): r for r in ps.endings(ps.load_records([f]), "a", "b")}
    assert out["empty", "a"]["success"] == 1.0 and out["empty", "a"]["steps"] == 50.0
    assert out["empty", "a"]["travelled / route"] == pytest.approx(1.0)
    b = out["empty", "b"]
    assert (b["success"], b["arrived, >= 3 collisions"], b["timed out"]) == (0.0, 0.5, 0.5)
    assert b["travelled / route"] == pytest.approx((22 / 20 + 4 / 20) / 2)
    assert b["steps"] == pytest.approx(160.0)
    assert out["obstacle", "a"]["left the sidewalk"] == 1.0
    assert out["obstacle", "b"]["fell"] == 1.0 and out["obstacle", "b"]["timed out"] == 0.0
    everything = out["all", "b"]
    assert everything["n"] == 3 and sum(everything[e] for e in ps.ENDINGS) == pytest.approx(1)
    assert everything["fell"] == pytest.approx(1 / 3)
    # an older line without the ending fields counts as a time-out, its distance unknown
    old = {"controller": "a", "task": "empty", "scene": 0, "route": 0, "success": 0.0,
           "suite": "navbench-mjx-v1"}
    assert ps.ending(old) == "timed out"
    text = ps.run(ps.PairedConfig(episodes=(str(f),), a="a", b="b",
                                  out_dir=str(tmp_path / "runs")))
    assert text.index("p (exact McNemar)") < text.index("How the episodes end")
    assert "| all | b | 3 |" in text


def test_the_same_controller_from_two_files_pairs_by_file_position(tmp_path):
    """A repeat of one eval: ``bc`` in both files is refused by its bare name (it would pick
    one file silently) and paired as ``bc@1`` / ``bc@2``; a name in one file keeps both labels."""
    def write(name, successes, extra=()):
        rows = [{"controller": "bc", "task": "empty", "scene": i, "route": 0,
                 "success": float(s), "suite": "navbench-mjx-v1"}
                for i, s in enumerate(successes)]
        rows += [{"controller": c, "task": "empty", "scene": 0, "route": 0, "success": 1.0,
                  "suite": "navbench-mjx-v1"} for c in extra]
        f = tmp_path / name
        f.write_text("".join(json.dumps(r) + "\n" for r in rows))
        return f

    first, again = write("first.jsonl", (1, 1, 0, 0), ("rl",)), write("again.jsonl", (1, 0, 1, 1))
    eps = ps.load([first, again])
    (row,) = [r for r in ps.compare(eps, "bc@1", "bc@2") if r["task"] == "all"]
    assert (row["bc@2 only"], row["bc@1 only"], row["n"]) == (2, 1, 4)
    with pytest.raises(SystemExit, match="bc in more than one file: name it NAME@I"):
        ps.compare(eps, "bc", "rl")
    (row,) = [r for r in ps.compare(eps, "bc@1", "rl") if r["task"] == "all"]
    assert row["n"] == 1 and ps.compare(eps, "rl", "rl@1")[-1]["n"] == 1
