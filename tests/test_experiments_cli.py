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
