"""Training success of RL runs per task, pooled over windows of iterations.

    python -m experiments.training_curve runs/finetune-<stamp>/metrics.jsonl \\
        [more metrics.jsonl ...] [window=40] [until=N] [out=curve.md]

Each row of an ``s2e finetune`` run's metrics.jsonl is one iteration (``step``) with the mean
success of the episodes that ended in it (``episode/success``, per task
``episode/success_<task>``) and their number (``episodes``, ``episodes_<task>``). A window's
success is the episode-weighted mean over its iterations (episodes that ended in them,
pooled), so a window with few episodes of a task counts for few. Windows are consecutive,
``window`` iterations each, from the first iteration to ``until`` (the last iteration if 0;
give it to compare runs of different lengths at equal iterations); the last window may be
shorter. A file may be gzipped (``metrics.jsonl.gz``, as kept under results/). The table is
written to ``runs/training-curve-<stamp>/curve.md`` beside its config.json (and to ``out``).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

from envs.config import TASKS
from experiments import report
from experiments.paired_success import read_lines
from s2e_jax import cli
from s2e_jax.config import ConfigError


@dataclasses.dataclass(frozen=True)
class CurveConfig:
    name: str = "training-curve"
    out_dir: str = "runs"
    metrics: tuple[str, ...] = ()       # metrics.jsonl files of s2e finetune runs (positional)
    window: int = 40                    # iterations per window
    until: int = 0                      # last iteration counted (0: the run's last)
    out: str = ""                       # also write the table to this file


def presets() -> dict[str, CurveConfig]:
    return {"default": CurveConfig()}


COMMAND = cli.Command("experiments.training_curve", __doc__.split("\n")[0],
                      "experiments.training_curve:presets", "experiments.training_curve:run",
                      ("metrics",), variadic=True)


def load_rows(path: str) -> list[dict]:
    """The iteration rows of one metrics.jsonl (or .jsonl.gz), sorted by ``step``."""
    p = pathlib.Path(path)
    if not p.exists() and not p.with_name(p.name + ".gz").exists():
        raise ConfigError(f"metrics: {path} does not exist")
    rows = []
    for n, line in enumerate(read_lines(p), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise ConfigError(f"metrics: {p} line {n} is not JSON ({e.msg})") from None
        if "episodes" in row and "episode/success" in row and "step" in row:
            rows.append(row)
    if not rows:
        raise ConfigError(f"metrics: {p} has no iteration rows (step, episodes, episode/success)"
                          ": is it the metrics.jsonl of an s2e finetune run?")
    return sorted(rows, key=lambda r: r["step"])


def pooled(rows: list[dict]) -> dict[str, float | int]:
    """Episode-weighted success over ``rows`` (all tasks and per task), with episode counts
    and the mean collisions per episode."""
    out: dict[str, float | int] = {}
    for task in ("",) + TASKS:
        suffix = f"_{task}" if task else ""
        counts = [float(r.get("episodes" + suffix, 0.0)) for r in rows]
        n = sum(counts)
        s = sum(float(r.get("episode/success" + suffix, 0.0)) * c
                for r, c in zip(rows, counts, strict=True) if c)
        out[task or "all"] = s / n if n else float("nan")
        out[f"n_{task or 'all'}"] = int(round(n))
    n = out["n_all"]
    col = sum(float(r.get("episode/collisions", 0.0)) * float(r["episodes"]) for r in rows)
    out["collisions"] = col / n if n else float("nan")
    return out


def windows(rows: list[dict], window: int, until: int = 0) -> list[tuple[int, int, dict]]:
    """``(first step, last step, pooled(...))`` per consecutive window of ``window`` iterations
    up to ``until`` (all if 0); windows without a row are left out."""
    if window < 1:
        raise ConfigError(f"window: must be >= 1 (got {window})")
    last = rows[-1]["step"] if until <= 0 else until
    first = rows[0]["step"]
    out = []
    for lo in range(first, last + 1, window):
        hi = min(lo + window - 1, last)
        sel = [r for r in rows if lo <= r["step"] <= hi]
        if sel:
            out.append((lo, hi, pooled(sel)))
    return out


def run(cfg: CurveConfig) -> str:
    """The table of every run's windows, printed and written to the run folder."""
    if not cfg.metrics:
        raise ConfigError("metrics: give the metrics.jsonl files of s2e finetune runs")
    head = ("| run | iterations | episodes | success | " + " | ".join(TASKS)
            + " | collisions / episode |")
    lines = [head, "|---|---|---:|---:|" + "---:|" * len(TASKS) + "---:|"]
    for path in cfg.metrics:
        rows = load_rows(path)
        name = pathlib.Path(path).name
        label = (pathlib.Path(path).parent.name if name.startswith("metrics.jsonl")
                 else name.split(".jsonl")[0])
        for lo, hi, p in windows(rows, cfg.window, cfg.until):
            cells = [f"{p[t]:.3f} ({p['n_' + t]})" for t in TASKS]
            lines.append(f"| {label} | {lo}-{hi} | {p['n_all']} | {p['all']:.3f} | "
                         + " | ".join(cells) + f" | {p['collisions']:.2f} |")
    text = ("Training success, episodes pooled per window of iterations (per task: success "
            "(episodes)):\n\n" + "\n".join(lines) + "\n")
    return report(cfg, "curve.md", text)


def main(argv=None) -> int:
    """``python -m experiments.training_curve METRICS... [window=N] [until=N] [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    raise SystemExit(main())
