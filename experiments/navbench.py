"""The paper's main table on NavBench-MJX: every method's SR / CT per task, one command.

    python experiments/navbench.py bc=BC.msgpack full=runs/finetune-<stamp> \\
        bc-single=S.msgpack discrete=D.msgpack sft=SFT.msgpack decft=runs/finetune-<stamp> \\
        ppo-scratch=runs/finetune-<stamp> [--preset quick] [--results RESULTS.md] [key=value]

Each ``label=path`` is an exported policy or a run folder (pretraining or finetuning); the
expert, straight-to-goal and random references are always added. Rows follow the paper's
order (expert, BC, BC-Single, Discrete, SFT, DecFT-RL, PPO from scratch, Full); methods not
given are listed as not run. ``--results`` appends the table, with the command and card, to
a Markdown file. Extra ``key=value`` arguments are ``s2e eval`` overrides.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import pathlib
import sys

from s2e_jax import config as config_lib
from s2e_jax import evaluate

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


def main(argv=None) -> dict:
    import jax

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("entries", nargs="*", help="label=path policies, then key=value overrides")
    p.add_argument("--preset", default="default", choices=list(evaluate.presets()))
    p.add_argument("--results", default="", help="append the table to this Markdown file")
    p.add_argument("--name", default="navbench")
    args, rest = p.parse_known_args(argv)
    entries = list(args.entries) + rest
    bad = [e for e in entries if "=" not in e]
    if bad:
        p.error(f"expected label=path or key=value, got {bad}")
    keys = {f.name for f in dataclasses.fields(evaluate.EvalConfig)}
    head = lambda e: e.split("=", 1)[0].split(".")[0]
    policies = [e for e in entries if head(e) not in keys]
    overrides = [e for e in entries if head(e) in keys]
    cfg = config_lib.apply_overrides(evaluate.presets()[args.preset], overrides)
    cfg = dataclasses.replace(cfg, name=args.name, policy=tuple(policies))
    results = evaluate.run(cfg)
    md = table(results, cfg.tasks)
    print(md)
    if args.results:
        when = datetime.date.today().isoformat()
        card = jax.devices()[0].device_kind
        cmd = "python experiments/navbench.py " + " ".join(argv or sys.argv[1:])
        with open(args.results, "a") as f:
            f.write(f"\n## NavBench-MJX main table ({when}, {card})\n\n"
                    f"`{cmd}`\n\n{evaluate.VERSION}: {cfg.bench.scenes} scenes x "
                    f"{cfg.bench.routes} routes per task, {cfg.bench.steps}-step episodes.\n\n"
                    f"{md}")
        print(f"appended to {pathlib.Path(args.results).resolve()}")
    return results


if __name__ == "__main__":
    main()
