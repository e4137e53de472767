"""One navigation model on three robots: the paper's cross-embodiment table on NavBench-MJX
(issue 18 item 6; paper, "Cross-Embodiment Generality": SR / RC / SPL per robot).

    python -m experiments.cross_embodiment policy=bc=BC.msgpack[,mixed=MIXED.msgpack] \\
        [robots=wheeled,quadruped,humanoid] [locomotion=auto] [--preset quick] [key=value ...]

The config is ``s2e eval``'s (every key, presets default / quick / tiny) with the three
robots, the expert and straight-to-goal references and ``locomotion=auto`` as defaults:
each legged robot walks on its simulated legs under its shipped walking policy
(``assets/locomotion/``) where one ships and slides its planar base otherwise; the table
says which. Every controller runs the same episodes on every robot. Outputs, beside
``s2e eval``'s in ``runs/cross-embodiment-<stamp>/``: ``cross_embodiment.md`` with, per
task, rows robot x controller (SR with its Wilson interval, RC, SPL, CT, falls) and, per
policy, the exact McNemar test of each robot against the first robot on the same episodes
(with two robots or more) and of each controller against the first one, per robot.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys
from collections import defaultdict
from typing import Literal

from experiments.paired_success import compare
from s2e_jax import cli, evaluate


@dataclasses.dataclass(frozen=True)
class CrossEmbodimentConfig(evaluate.EvalConfig):
    """``s2e eval``'s config, with the three robots and their locomotion as defaults."""

    name: str = "cross-embodiment"
    robots: tuple[str, ...] = ("wheeled", "quadruped", "humanoid")
    references: tuple[str, ...] = ("expert", "straight")
    locomotion: Literal["ideal", "legged", "auto"] = "auto"
    plots_per_task: int = 0


def presets() -> dict[str, CrossEmbodimentConfig]:
    own = {"name", "robots", "references", "locomotion", "plots_per_task"}   # defaults above
    out = {}
    for k, v in evaluate.presets().items():
        kw = {f.name: getattr(v, f.name) for f in dataclasses.fields(v) if f.name not in own}
        out[k] = CrossEmbodimentConfig(**kw)
    return out


COMMAND = cli.Command("experiments.cross_embodiment", __doc__.split("\n")[0],
                      "experiments.cross_embodiment:presets",
                      "experiments.cross_embodiment:run", ("policy",), variadic=True)


def _fmt(s: dict, k: str) -> str:
    return f"{s[k]['mean']:.2f}"


def table(results: dict, locomotion: dict[str, str], tasks: tuple[str, ...]) -> str:
    """Per task: rows robot (locomotion) x controller with SR [Wilson 95%], RC, SPL, CT,
    falls; from ``s2e eval``'s ``{controller: {robot: {task: summary}}}``."""
    robots = list(locomotion)
    lines = []
    for task in tasks:
        lines += [f"### {task}", "", "| robot | controller | n | SR | RC | SPL | CT | falls |",
                  "|---|---|---|---|---|---|---|---|"]
        for robot in robots:
            for ctrl, by in results.items():
                s = by.get(robot, {}).get(task)
                if s is None:
                    continue
                sr = s["success"]
                lines.append(f"| {robot} ({locomotion[robot]}) | {ctrl} | {sr['n']} | "
                             f"{sr['mean']:.2f} [{sr['lo']:.2f}, {sr['hi']:.2f}] | "
                             + " | ".join(_fmt(s, k) for k in ("route_completion", "spl",
                                                                "collisions", "fell"))
                             + " |")
        lines.append("")
    return "\n".join(lines)


def _paired(episodes: list[dict], fixed: str, fixed_values: list[str], pair: str,
            pair_values: list[str]) -> str:
    """For each ``fixed`` value (a controller or a robot), every ``pair`` value after the
    first against the first on the same episodes (task, scene, route): SR of both, the
    discordant counts and the exact McNemar p, per task and all
    (``experiments.paired_success.compare``)."""
    a = pair_values[0]
    lines = [f"| {fixed} | {pair} vs {a} | task | n | SR {a} | SR {pair} | {pair} only | "
             f"{a} only | p (exact McNemar) |", "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for f in fixed_values:
        eps: dict = defaultdict(dict)
        for e in episodes:
            if e[fixed] == f:
                eps[(e["task"], e["scene"], e["route"])][e[pair]] = e["success"]
        for b in pair_values[1:]:
            for r in compare(eps, a, b):
                lines.append(f"| {f} | {b} | {r['task']} | {r['n']} | {r['SR ' + a]:.2f} | "
                             f"{r['SR ' + b]:.2f} | {r[b + ' only']} | {r[a + ' only']} | "
                             f"{r['p (exact McNemar)']:.3g} |")
    return "\n".join(lines) + "\n"


def paired(episodes: list[dict], controllers: list[str], robots: list[str]) -> str:
    """Per controller, every robot after the first against the first."""
    return _paired(episodes, "controller", controllers, "robot", robots)


def paired_controllers(episodes: list[dict], controllers: list[str], robots: list[str]) -> str:
    """Per robot, every controller after the first against the first."""
    return _paired(episodes, "robot", robots, "controller", controllers)


def run(cfg: CrossEmbodimentConfig) -> dict:
    """``s2e eval`` on every robot, then the cross-embodiment tables in its run folder."""
    locomotion = {r: evaluate.robot_locomotion(r, cfg.locomotion) for r in cfg.robots}
    before = set(pathlib.Path(cfg.out_dir).glob(f"{cfg.name}-*"))
    results = evaluate.run(cfg)
    (run_dir,) = [p for p in pathlib.Path(cfg.out_dir).glob(f"{cfg.name}-*")
                  if p not in before and p.is_dir()]
    episodes = [json.loads(x) for x in (run_dir / "episodes.jsonl").read_text().splitlines()
                if x.strip()]
    head = (f"{evaluate.suite_name(cfg.bench)}, {cfg.bench.scenes} scenes x "
            f"{cfg.bench.routes} routes per task, the same episodes on every robot; "
            f"locomotion per robot in brackets (legged: simulated legs under the shipped "
            f"walking policy, a fall ends the episode; ideal: a planar base). SR with its "
            f"Wilson 95% interval; RC, SPL, CT (collisions), falls: means.")
    md = head + "\n\n" + table(results, locomotion, cfg.tasks)
    if len(cfg.robots) > 1:
        md += ("\n### paired: each robot against " + cfg.robots[0] + "\n\n"
               + paired(episodes, list(results), list(cfg.robots)))
    if len(results) > 1:
        md += (f"\n### paired: each controller against {next(iter(results))}, per robot\n\n"
               + paired_controllers(episodes, list(results), list(cfg.robots)))
    (run_dir / "cross_embodiment.md").write_text(md)
    print(md)
    print(f"cross-embodiment table: {run_dir / 'cross_embodiment.md'}")
    return results


def main(argv=None) -> int:
    """``python -m experiments.cross_embodiment policy=LABEL=PATH,... [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
