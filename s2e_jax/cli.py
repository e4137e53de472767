"""The ``s2e`` command line: one entry point, one subcommand per job.

Every subcommand is config driven::

    s2e <command> [--preset NAME] [--config config.json] [--show-config] [key=value]...

``--config`` restarts from a run's resolved ``config.json`` alone; overrides apply on top and
are checked (unknown key or wrong type: an error naming the key) before anything is compiled.
``resume=RUN`` without ``--preset`` / ``--config`` starts from ``RUN/config.json``.
Errors are one line, ``s2e <command>: error: ...``, exit code 2 for bad input (1 for an
internal error); ``S2E_DEBUG=1`` shows the traceback. The logic lives in the modules named
below; this file only wires them. :func:`run_experiment` gives a script (``python -m
experiments.NAME``) the same parsing, help and errors for a :class:`Command` it builds itself.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import os
import pathlib
import sys
from collections.abc import Callable, Sequence
from typing import Any

from s2e_jax import compile_cache
from s2e_jax import config as config_lib


@dataclasses.dataclass(frozen=True)
class Command:
    """A subcommand: ``presets`` and ``run`` are ``"module:function"`` paths, loaded lazily."""

    name: str
    help: str
    presets: str
    run: str
    positional: tuple[str, ...] = ()   # config keys filled by bare arguments, in order
    # without --preset / --config, an override of this key picks the preset of its value
    # (`s2e locomotion train robot=humanoid` starts from the humanoid preset)
    preset_key: str = ""
    # the last positional key (a tuple) takes every further bare argument
    variadic: bool = False


COMMANDS: tuple[Command, ...] = (
    Command("demo", "the whole pipeline at a small size (the README's main job)",
            "s2e_jax.demo:presets", "s2e_jax.demo:run"),
    Command("rollout", "roll out a built-in controller in the sidewalk envs; video + top-down plot",
            "s2e_jax.rollout:presets", "s2e_jax.rollout:run"),
    Command("bench env", "env throughput: nav-steps/s with camera at several world counts",
            "s2e_jax.bench_env:presets", "s2e_jax.bench_env:run"),
    Command("bench pretrain", "AGDM train step: samples/s and MFU (small, paper)",
            "s2e_jax.bench_pretrain:presets", "s2e_jax.bench_pretrain:run"),
    Command("bench ppo", "RAM-PPO iteration (rollout with camera + update): env-steps/s",
            "s2e_jax.bench_ppo:presets", "s2e_jax.bench_ppo:run"),
    Command("bench data", "loader throughput: samples/s on this machine's CPUs",
            "s2e_jax.data.bench:presets", "s2e_jax.data.bench:run"),
    Command("collect", "expert demonstrations from the sidewalk envs, written as shards",
            "s2e_jax.data.collect:presets", "s2e_jax.data.collect:run"),
    Command("convert gnm", "GNM/ViNT/NoMaD trajectory folders -> shards (SRC --out DST)",
            "s2e_jax.data.convert:presets", "s2e_jax.data.convert:run_gnm", ("src",)),
    Command("convert recon", "RECON HDF5 files -> shards (SRC --out DST rate_hz=...)",
            "s2e_jax.data.convert:presets", "s2e_jax.data.convert:run_recon", ("src",)),
    Command("pretrain", "AGDM pretraining of the anchor-GMM policy on shards",
            "s2e_jax.pretrain:presets", "s2e_jax.pretrain:run"),
    Command("finetune", "RAM + PPO in the sidewalk scenes from an exported BC policy",
            "s2e_jax.finetune:presets", "s2e_jax.finetune:run"),
    Command("sweep anchors", "pretrain with 1/4/8/16/64 anchors: minADE/mAP table and plot",
            "s2e_jax.sweep:presets", "s2e_jax.sweep:run"),
    Command("eval", "NavBench-MJX: policies (--policy FILE|RUN) and references, SR/RC/CT/SPL",
            "s2e_jax.evaluate:presets", "s2e_jax.evaluate:run"),
    Command("export", "policy from a run (RUN): msgpack (default), stablehlo or onnx (format=)",
            "s2e_jax.export:presets", "s2e_jax.artifact:export_run", ("run",)),
    Command("check-export", "replay an artefact's parity check (ARTEFACT): errors, latency, hashes",
            "s2e_jax.artifact:check_presets", "s2e_jax.artifact:check_run", ("artefact",)),
    Command("replay", "an export open loop on GNM footage (--policy FILE SRC): minADE/FDE, videos",
            "s2e_jax.replay:presets", "s2e_jax.replay:run", ("src",)),
    Command("locomotion train", "joystick locomotion (go2 / g1 in MJX) with brax PPO (robot=)",
            "s2e_jax.locomotion:presets", "s2e_jax.locomotion:run", preset_key="robot"),
    Command("locomotion eval", "velocity tracking, slow commands and falls of a walking policy",
            "s2e_jax.locomotion:eval_presets", "s2e_jax.locomotion:evaluate", ("policy",)),
    Command("anchors", "K-means anchors over shards, with the anchor plot",
            "s2e_jax.data.anchors:presets", "s2e_jax.data.anchors:run"),
    Command("data inspect", "trajectories, frames, hours, per-dataset stats, rejects (SRC)",
            "s2e_jax.data.inspect:presets", "s2e_jax.data.inspect:run", ("src",)),
)


def _load(path: str) -> Callable[..., Any]:
    module, fn = path.split(":")
    return getattr(importlib.import_module(module), fn)


def _epilog(presets: dict[str, Any]) -> str:
    name, cfg = next(iter(presets.items()))
    rows = config_lib.describe(cfg)
    width = max(len(k) for k, _, _ in rows)
    lines = [f"presets: {', '.join(presets)} (default: {name})", "",
             f"config keys (defaults of preset {name!r}):"]
    lines += [f"  {k:<{width}}  {t:<10} {v!r}" for k, t, v in rows]
    return "\n".join(lines)


def split_positional(cmd: Command, args: Sequence[str]) -> list[str]:
    """Turn bare arguments into ``key=value`` overrides for ``cmd.positional``."""
    out, bare, i = [], [], 0
    while i < len(args):
        a = args[i]
        if a.startswith("--"):
            out.append(a)
            if "=" not in a and i + 1 < len(args):
                out.append(args[i + 1])
                i += 1
        elif "=" in a:
            out.append(a)
        else:
            bare.append(a)
        i += 1
    keys = list(cmd.positional)
    if cmd.variadic and keys and len(bare) > len(keys):
        keys += [keys[-1]] * (len(bare) - len(keys))    # repeated tuple keys collect
    if len(bare) > len(keys):
        raise config_lib.ConfigError(
            f"unexpected argument {bare[len(cmd.positional)]!r}: use key=value or --key value")
    return [f"{k}={v}" for k, v in zip(keys, bare, strict=False)] + out


def resolve_config(cmd: Command, preset: str | None, config_path: str | None,
                   overrides: Sequence[str], *, prog: str = "") -> Any:
    """The config a command runs with: preset or JSON file, then overrides (``prog``: the
    command's name in errors, default ``s2e <name>``)."""
    overrides = split_positional(cmd, overrides)
    presets = _load(cmd.presets)()
    resume = [o.split("=", 1)[1] for o in overrides if o.startswith("resume=")]
    if config_path is None and preset is None and resume and resume[-1]:
        config_path = str(pathlib.Path(resume[-1]) / "config.json")
        if not pathlib.Path(config_path).is_file():
            raise config_lib.ConfigError(f"resume: {config_path} not found (not a run folder)")
    if config_path is not None:
        cls = type(next(iter(presets.values())))
        cfg = config_lib.load_json(cls, config_path)
    else:
        picked = [o.split("=", 1)[1] for o in overrides
                  if cmd.preset_key and o.startswith(cmd.preset_key + "=")]
        name = preset or (picked[-1] if picked and picked[-1] in presets else None) \
            or next(iter(presets))
        if name not in presets:
            known = ", ".join(presets)
            raise config_lib.ConfigError(
                f"unknown preset {name!r} for `{prog or 's2e ' + cmd.name}` (known: {known})")
        cfg = presets[name]
    return config_lib.apply_overrides(cfg, overrides)


class _CommandParser(argparse.ArgumentParser):
    """Renders the command's config keys into ``--help`` only when help is printed."""

    def format_help(self) -> str:
        cmd = self.get_default("_cmd")
        if cmd is not None:
            self.epilog = _epilog(_load(cmd.presets)())
        return super().format_help()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="s2e", description=__doc__.split("\n\n")[0], allow_abbrev=False,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_CommandParser)
    groups: dict[str, argparse._SubParsersAction] = {}
    for cmd in COMMANDS:
        words = cmd.name.split()
        target = sub
        if len(words) == 2:
            if words[0] not in groups:
                g = sub.add_parser(words[0], help=f"{words[0]} subcommands")
                groups[words[0]] = g.add_subparsers(dest="subcommand", metavar="SUBCOMMAND",
                                                    parser_class=_CommandParser)
            target = groups[words[0]]
        p = target.add_parser(words[-1], help=cmd.help, description=cmd.help, allow_abbrev=False,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
        _add_options(p, cmd)
    return parser


def _add_options(p: argparse.ArgumentParser, cmd: Command) -> None:
    p.add_argument("--preset", default=None, help="named config to start from")
    p.add_argument("--config", default=None, help="a config.json to restart from")
    p.add_argument("--show-config", action="store_true",
                   help="print the resolved config as JSON and exit")
    p.set_defaults(_cmd=cmd)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    cmd: Command | None = getattr(args, "_cmd", None)
    if cmd is None:
        parser.print_help()
        return 2
    return _execute(cmd, args, rest, f"s2e {cmd.name}")


def run_experiment(cmd: Command, argv: Sequence[str] | None = None) -> int:
    """``python -m experiments.NAME [--preset P] [--config F] [--show-config] [key=value]...``:
    ``cmd`` (built by the script, ``cmd.name`` its module) parsed, checked and run exactly as
    an ``s2e`` subcommand; returns the exit code."""
    prog = f"python -m {cmd.name}"
    parser = _CommandParser(prog=prog, description=cmd.help, allow_abbrev=False,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_options(parser, cmd)
    args, rest = parser.parse_known_args(sys.argv[1:] if argv is None else argv)
    return _execute(cmd, args, rest, prog)


def _execute(cmd: Command, args: argparse.Namespace, rest: Sequence[str], prog: str) -> int:
    """Resolve the config (exit 2 on a bad key or value), show it or run the job."""
    try:
        cfg = resolve_config(cmd, args.preset, args.config, rest, prog=prog)
    except config_lib.ConfigError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    if args.show_config:
        print(config_lib.to_json(cfg))
        return 0
    try:
        compile_cache.enable()
        _load(cmd.run)(cfg)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - one line per error; S2E_DEBUG=1 shows the traceback
        if os.environ.get("S2E_DEBUG", "") not in ("", "0"):
            raise
        if isinstance(getattr(e, "exit_code", None), int):   # a reported failure
            print(f"{prog}: {e}", file=sys.stderr)
            return e.exit_code
        user = is_user_error(e)
        print(f"{prog}: error: {e}" + ("" if user else
              f" ({type(e).__name__}: an internal error; S2E_DEBUG=1 shows the traceback)"),
              file=sys.stderr)
        return 2 if user else 1
    return 0


def is_user_error(e: BaseException) -> bool:
    """Bad input (a file, a key, a value) rather than a defect: the project's own error types,
    ValueError (ConfigError, ShardError, RobotModelError are ones), missing / unreadable files,
    and a non-finite loss (its message names the last checkpoint)."""
    if isinstance(e, ValueError | OSError | FloatingPointError):
        return True
    return any(c.__module__.split(".")[0] in ("s2e_jax", "envs") for c in type(e).__mro__)


if __name__ == "__main__":
    sys.exit(main())
