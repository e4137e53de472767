"""The paper's main table from saved NavBench-MJX episode files, without evaluating again.

    python -m experiments.main_table methods=bc=A.jsonl.gz,bc-single=B.jsonl.gz:bc-single \\
        methods=full=C.jsonl.gz,expert=D.jsonl.gz:expert [baseline=bc] [out=table.md]

Each ``method=FILE[:CONTROLLER]`` of ``methods`` (comma-separated; the key may be given more
than once) names an ``s2e eval`` episode file (gzipped or not) and,
where the file holds several controllers, which one; methods are the keys of
``experiments.navbench.ROWS`` (expert, bc, bc-single, discrete, sft, decft, ppo-scratch, full,
straight, random) or any other label. Every method must cover the same episodes (the same
suite, tasks, scenes and routes), so that each row is paired with the baseline's: per task
SR / CT, SR over all tasks with its Wilson 95% interval, SPL, and the exact McNemar test
against ``baseline`` (successes won / lost, p) over all tasks and per task. The table goes
to ``runs/main-table-<stamp>/main_table.md`` beside its config.json (and to ``out``).
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from experiments import report
from experiments.navbench import ROWS
from experiments.paired_success import load_records, mcnemar_exact
from s2e_jax import cli
from s2e_jax.config import ConfigError
from s2e_jax.evaluate import wilson

TASK_ORDER = ("empty", "obstacle", "pedestrian", "both")


@dataclasses.dataclass(frozen=True)
class MainTableConfig:
    name: str = "main-table"
    out_dir: str = "runs"
    methods: tuple[str, ...] = ()       # method=FILE[:CONTROLLER], ... (positional)
    baseline: str = "bc"                # every row is paired with this method
    out: str = ""                       # also write the table to this file


def presets() -> dict[str, MainTableConfig]:
    return {"default": MainTableConfig()}


COMMAND = cli.Command("experiments.main_table", __doc__.split("\n")[0],
                      "experiments.main_table:presets", "experiments.main_table:run",
                      ("methods",), variadic=True)


def parse(specs: tuple[str, ...], baseline: str) -> dict[str, tuple[str, str]]:
    """``{method: (file, controller or "")}`` of ``methods``, the baseline among them."""
    methods = {}
    for a in specs:
        k, eq, v = a.partition("=")
        if not eq or not k or not v:
            raise ConfigError(f"methods: {a!r}: expected method=FILE[:CONTROLLER]")
        path, _, ctrl = v.partition(":")
        methods[k] = (path, ctrl)
    if not methods:
        raise ConfigError("methods: give method=FILE[:CONTROLLER] for each row "
                          "(methods=bc=A.jsonl.gz,full=B.jsonl.gz)")
    if baseline not in methods:
        raise ConfigError(f"baseline={baseline!r} is not among the methods ({', '.join(methods)})")
    return methods


def episodes(path: str, ctrl: str) -> dict:
    """``{(task, scene, route): episode}`` of one controller of one file."""
    recs = load_records([path])
    names = sorted({c for v in recs.values() for c in v if "@" not in c})
    if not ctrl:
        if len(names) != 1:
            raise ConfigError(f"{path} holds {names}: name one as FILE:CONTROLLER")
        ctrl = names[0]
    if ctrl not in names:
        raise ConfigError(f"{path} has no controller {ctrl!r} (it has {names})")
    return {k: v[ctrl] for k, v in recs.items() if ctrl in v}


def build(methods: dict[str, dict], baseline: str) -> str:
    """The markdown table of ``{method: episodes}`` paired against ``baseline``."""
    keys = set(methods[baseline])
    for m, eps in methods.items():
        if set(eps) != keys:
            raise ConfigError(f"{m} covers {len(eps)} episodes, {baseline} "
                              f"{len(keys)}, {len(set(eps) & keys)} shared: not the same suite")
    tasks = [t for t in TASK_ORDER if any(k[0] == t for k in keys)]
    names = dict(ROWS)
    order = [k for k, _ in ROWS if k in methods] + [m for m in methods if m not in names]
    head = ("| method | " + " | ".join(f"{t} SR / CT" for t in tasks)
            + " | all SR [95%] | SPL | vs " + baseline + ": won / lost (p) | per task p |")
    lines = [head, "|---|" + "---|" * (len(tasks) + 4)]
    base = methods[baseline]
    for m in order:
        eps = methods[m]
        cells = []
        for t in tasks:
            ks = [k for k in keys if k[0] == t]
            sr = np.mean([eps[k]["success"] for k in ks])
            ct = np.mean([eps[k]["collisions"] for k in ks])
            cells.append(f"{sr:.2f} / {ct:.2f}")
        n = len(keys)
        wins = sum(float(eps[k]["success"]) for k in keys)
        lo, hi = wilson(wins, n)
        spl = np.mean([eps[k].get("spl", np.nan) for k in keys])
        if m == baseline:
            cmp, per = "", ""
        else:
            b = sum(1 for k in keys if eps[k]["success"] > base[k]["success"])
            c = sum(1 for k in keys if eps[k]["success"] < base[k]["success"])
            cmp = f"{b} / {c} ({mcnemar_exact(b, c):.2g})"
            per = ", ".join(
                f"{t} {mcnemar_exact(*_bc(eps, base, [k for k in keys if k[0] == t])):.2g}"
                for t in tasks)
        lines.append(f"| {names.get(m, m)} | " + " | ".join(cells)
                     + f" | {wins / n:.3f} [{lo:.2f}, {hi:.2f}] | {spl:.2f} | {cmp} | {per} |")
    n_scenes = len({k[1] for k in keys})
    return (f"{len(keys)} episodes ({len(tasks)} tasks, {n_scenes} scenes), every method on "
            f"the same ones\n\n" + "\n".join(lines) + "\n")


def _bc(eps, base, ks) -> tuple[int, int]:
    return (sum(1 for k in ks if eps[k]["success"] > base[k]["success"]),
            sum(1 for k in ks if eps[k]["success"] < base[k]["success"]))


def run(cfg: MainTableConfig) -> str:
    """The table of ``cfg.methods`` paired with ``cfg.baseline``, printed and written."""
    methods = parse(cfg.methods, cfg.baseline)
    text = build({m: episodes(*v) for m, v in methods.items()}, cfg.baseline)
    return report(cfg, "main_table.md", text)


def main(argv=None) -> int:
    """``python -m experiments.main_table methods=LABEL=FILE[:CONTROLLER],... [key=value]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
