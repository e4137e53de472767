"""The paper's main table on NavBench-MJX: every method's SR / CT per task, one command.

    python -m experiments.navbench policy=bc=BC.msgpack,full=runs/finetune-<stamp> \\
        policy=bc-single=S.msgpack,discrete=D.msgpack,sft=SFT.msgpack \\
        policy=decft=runs/finetune-<stamp>,ppo-scratch=runs/finetune-<stamp> \\
        [--preset quick] [results=RESULTS.md] [key=value ...]

Each ``label=path`` of ``policy`` (also bare arguments) is an exported policy or a run folder
(pretraining or finetuning); the expert, straight-to-goal and random references are always
added. Rows follow the paper's order (expert, BC, BC-Single, Discrete, SFT, DecFT-RL, PPO from
scratch, Full); methods not given are listed as not run. The config is ``s2e eval``'s (every
key, presets default / quick / tiny) plus ``results``, which appends the table, with the
command and card, to a Markdown file. Outputs: ``s2e eval``'s, in ``runs/navbench-<stamp>/``.
"""

from __future__ import annotations

import dataclasses
import datetime
import pathlib
import sys

from s2e_jax import cli, evaluate
from s2e_jax import config as config_lib


@dataclasses.dataclass(frozen=True)
class NavbenchConfig(evaluate.EvalConfig):
    """``s2e eval``'s config and where to append the table."""

    name: str = "navbench"
    results: str = ""           # append the table, with the command and card, to this file


def presets() -> dict[str, NavbenchConfig]:
    return {k: NavbenchConfig(**{f.name: getattr(v, f.name) for f in dataclasses.fields(v)
                                 if f.name != "name"})
            for k, v in evaluate.presets().items()}


COMMAND = cli.Command("experiments.navbench", __doc__.split("\n")[0],
                      "experiments.navbench:presets", "experiments.navbench:run",
                      ("policy",), variadic=True)


ROWS = (("expert", "Expert (privileged)"), ("bc", "S2E-BC"), ("bc-single", "S2E-BC-Single"),
        ("discrete", "S2E-Discrete"), ("sft", "S2E-SFT"), ("decft", "DecFT-RL"),
        ("ppo-scratch", "S2E-PPO (scratch)"), ("full", "S2E-Full (BC + RAM-PPO)"),
        ("straight", "straight to goal"), ("random", "random"))


def table(results: dict, tasks: tuple[str, ...], only_given: bool = False) -> str:
    """Rows: methods; per task SR (up) and CT (down), as the paper's main table (methods not
    in ``results`` listed as not run, unless ``only_given``)."""
    head = "| method | " + " | ".join(f"{t} SR / CT" for t in tasks) + " |"
    lines = [head, "|---|" + "---|" * len(tasks)]
    known = [k for k, _ in ROWS]
    extra = [(k, k) for k in results if k not in known]
    for key, name in list(ROWS) + extra:
        if key not in results:
            if only_given:
                continue
            lines.append(f"| {name} | " + " | ".join("not run" for _ in tasks) + " |")
            continue
        by = next(iter(results[key].values()))
        cells = [f"{by[t]['success']['mean']:.2f} / {by[t]['collisions']['mean']:.2f}"
                 for t in tasks]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _command(cfg: NavbenchConfig) -> str:
    """The command line of ``cfg``: its keys that differ from the default preset."""
    default = dict((k, v) for k, _, v in config_lib.describe(NavbenchConfig()))
    args = [f"{k}={','.join(map(str, v)) if isinstance(v, tuple) else v}"
            for k, _, v in config_lib.describe(cfg) if default[k] != v and k != "results"]
    return " ".join(["python -m experiments.navbench", *args])


def run(cfg: NavbenchConfig) -> dict:
    import jax

    results = evaluate.run(cfg)
    md = table(results, cfg.tasks)
    print(md)
    if cfg.results:
        when = datetime.date.today().isoformat()
        card = jax.devices()[0].device_kind
        with open(cfg.results, "a") as f:
            f.write(f"\n## NavBench-MJX main table ({when}, {card})\n\n"
                    f"`{_command(cfg)}`\n\n{evaluate.VERSION}: {cfg.bench.scenes} scenes x "
                    f"{cfg.bench.routes} routes per task, {cfg.bench.steps}-step episodes.\n\n"
                    f"{md}")
        print(f"appended to {pathlib.Path(cfg.results).resolve()}")
    return results


def main(argv=None) -> int:
    """``python -m experiments.navbench policy=LABEL=PATH,... [--preset P] [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
