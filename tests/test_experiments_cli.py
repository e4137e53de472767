"""Every script in experiments/ parses like an ``s2e`` subcommand: ``--help`` lists its
presets and config keys, an unknown key is refused (exit 2, the key named) before anything
runs, ``--show-config`` prints the resolved config as JSON."""

from __future__ import annotations

import dataclasses
import importlib
import json
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
NAMES = sorted(p.stem for p in (ROOT / "experiments").glob("*.py") if p.stem != "__init__")


@pytest.fixture(params=NAMES)
def module(request):
    return importlib.import_module(f"experiments.{request.param}")


def test_help_lists_presets_and_keys(module, capsys):
    with pytest.raises(SystemExit) as e:
        module.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    cfg = module.presets()["default"]
    assert "presets: default" in out and "--show-config" in out
    for f in dataclasses.fields(cfg):
        assert f.name in out
    assert {"name", "out_dir"} <= {f.name for f in dataclasses.fields(cfg)}


def test_unknown_key_exits_2_naming_it(module, capsys):
    assert module.main(["no_such_key=1"]) == 2
    err = capsys.readouterr().err
    assert "no_such_key" in err and f"experiments.{module.__name__.split('.')[-1]}" in err
    assert len(err.strip().splitlines()) == 1


def test_show_config_prints_json(module, capsys, tmp_path):
    assert module.main(["--show-config", f"out_dir={tmp_path}"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["out_dir"] == str(tmp_path)
    assert list(tmp_path.iterdir()) == []           # nothing ran


def test_a_wrong_type_and_an_unknown_preset_exit_2(capsys):
    from experiments import paired_success

    assert paired_success.main(["--preset", "nope"]) == 2
    assert "unknown preset 'nope'" in capsys.readouterr().err
    assert paired_success.main(["a=x", "b=y", "--out_dir", "3", "episodes=[1]"]) == 2
    assert "episodes" in capsys.readouterr().err


def test_positional_arguments_fill_config_keys(capsys, tmp_path):
    from experiments import paired_success

    assert paired_success.main(["x.jsonl", "y.jsonl", "--a", "bc", "b=full",
                                "--show-config"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["episodes"] == ["x.jsonl", "y.jsonl"] and (shown["a"], shown["b"]) == (
        "bc", "full")


@pytest.mark.slow
def test_compile_flags_times_a_cold_compile_per_flag_set(tmp_path):
    """experiments/compile_flags.py: one row per (program, flag set), each a cold compile in
    its own process; equal flags give the same checksum; an unknown program is refused."""
    from experiments import compile_flags
    from s2e_jax.config import ConfigError

    flags = "--xla_backend_optimization_level=0;--xla_backend_optimization_level=0"
    text = compile_flags.run(compile_flags.CompileFlagsConfig(
        out_dir=str(tmp_path), programs=("pretrain",), flags=flags,
        out=str(tmp_path / "t.md")))
    rows = [r.split("|")[1:-1] for r in text.splitlines()[2:]]
    assert len(rows) == 2 and all(r[0].strip() == "pretrain" for r in rows)
    assert all(float(r[3]) > 0 for r in rows)                  # compile seconds
    assert rows[0][6] == rows[1][6]                            # same program, same outputs
    assert all(float(r[8]) > 0 for r in rows)                  # compile CPU seconds
    assert (tmp_path / "t.md").read_text().strip() == text
    assert len(list(tmp_path.glob("compile-flags-*/compile.md"))) == 1
    with pytest.raises(ConfigError, match="unknown"):
        compile_flags.run(compile_flags.CompileFlagsConfig(programs=("nope",)))


def test_bench_update_refuses_a_bad_variant_before_compiling(capsys, tmp_path):
    from experiments import bench_update

    assert bench_update.main(["variants=cross_attention=fused", f"out_dir={tmp_path}"]) == 2
    assert "cross_attention=fused" in capsys.readouterr().err
    assert bench_update.main(["variants=no_such=1", f"out_dir={tmp_path}"]) == 2
    assert "no_such" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_bench_update_times_two_variants_of_the_same_maths(tmp_path):
    """The tiny model's update, projected and folded cross-attention: a row each with a time,
    the folded one's parameters after one update equal to the projected one's (float32)."""
    from experiments import bench_update

    cfg = dataclasses.replace(bench_update.presets()["tiny"], out_dir=str(tmp_path),
                              profile_dir=str(tmp_path / "prof"),
                              finetune=dataclasses.replace(
                                  bench_update.presets()["tiny"].finetune, dtype="float32"))
    bench_update.run(cfg)
    # a trace and the optimised HLO per variant, which profile_summary reads
    from experiments import profile_summary

    for name in ("cross_attention-project", "cross_attention-fold"):
        where = tmp_path / "prof" / name
        assert "HloModule" in (where / "update.hlo.txt").read_text()
        assert list(where.glob("plugins/profile/*/*.trace.json.gz"))
    assert profile_summary.main([str(tmp_path / "prof" / "cross_attention-fold"), "top=5",
                                 f"out_dir={tmp_path / 'summary'}"]) == 0
    (summary,) = (tmp_path / "summary").glob("profile-summary-*/profile.md")
    assert "| op | total ms |" in summary.read_text()
    (run,) = tmp_path.glob("bench-update-*")
    rows = json.loads((run / "update.json").read_text())
    assert [r["variant"] for r in rows] == ["cross_attention=project", "cross_attention=fold"]
    assert all(r["ms_per_update"] > 0 and "error" not in r for r in rows)
    assert rows[0]["memory_tokens"] == rows[1]["memory_tokens"] > 0
    assert 0 <= rows[1]["max_param_diff"] < 1e-4 and rows[1]["speedup"] > 0
    # folded: the memory's 83 tokens are never projected (d=32, 2 heads, 4 queries): per
    # cross-attention 50k against 191k multiply-adds, so fewer FLOPs per update
    assert 0 < rows[1]["flops_per_update"] < rows[0]["flops_per_update"]
    assert all(r["mfu"] > 0 for r in rows)
    assert "| cross_attention=fold |" in (run / "update.md").read_text()
