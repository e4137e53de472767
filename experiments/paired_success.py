"""Paired success of two controllers on the same NavBench-MJX episodes (exact McNemar test).

    python -m experiments.paired_success runs/navbench-<stamp>/episodes.jsonl \\
        [more episodes.jsonl ...] a=bc b=full [out=paired.md]
    python -m experiments.paired_success first/episodes.jsonl again/episodes.jsonl a=bc@1 b=bc@2

Every ``s2e eval`` run writes one line per episode; runs of the same suite (and split) share
the episodes (scene, route, task), so two controllers can come from one run or two. Per task
and pooled: ``b_only`` (episodes only B succeeds in), ``a_only``, and the two-sided exact
binomial p-value of b_only against a_only (McNemar's exact test; the episodes both or
neither succeed in carry no information about the difference). Below it, how each
controller's episodes end on the same episodes: success, arrived with too many collisions,
left the sidewalk, fell, or ran out of steps, with the distance travelled over the route
length and the steps per episode (a policy that slows down shows as time-outs and a short
distance, not as collisions). A file may be gzipped
(``episodes.jsonl.gz``, as kept under results/); a named ``X.jsonl`` that is missing is read
from ``X.jsonl.gz`` if that exists. The table is written to
``runs/paired-success-<stamp>/paired.md`` beside its config.json (and to ``out``, if given).
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
import pathlib
import sys
from collections import defaultdict

from envs.config import TASKS
from experiments import report
from s2e_jax import cli
from s2e_jax.config import ConfigError


@dataclasses.dataclass(frozen=True)
class PairedConfig:
    name: str = "paired-success"
    out_dir: str = "runs"
    episodes: tuple[str, ...] = ()      # episodes.jsonl files of s2e eval runs (positional)
    a: str = ""                         # the baseline controller's label
    b: str = ""                         # the compared controller's label
    out: str = ""                       # also write the table to this file


def presets() -> dict[str, PairedConfig]:
    return {"default": PairedConfig()}


COMMAND = cli.Command("experiments.paired_success", __doc__.split("\n")[0],
                      "experiments.paired_success:presets", "experiments.paired_success:run",
                      ("episodes",), variadic=True)


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact p-value of ``b`` vs ``c`` discordant pairs (binomial, p = 1/2)."""
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def read_lines(path) -> list[str]:
    """The lines of a jsonl file, gzipped (``.gz``) or not; a missing ``X`` falls back to an
    existing ``X.gz``."""
    p = pathlib.Path(path)
    if not p.exists() and p.with_name(p.name + ".gz").exists():
        p = p.with_name(p.name + ".gz")
    if p.suffix == ".gz":
        with gzip.open(p, "rt") as f:
            return f.read().splitlines()
    return p.read_text().splitlines()


def load(paths) -> dict:
    """``{(task, scene, route): {controller: success}}`` with the suite label checked."""
    return successes(load_records(paths))


def successes(recs: dict) -> dict:
    """``load_records``'s lines reduced to ``{key: {controller: success}}``."""
    return {k: {c: float(r["success"]) for c, r in v.items()} for k, v in recs.items()}


def load_records(paths) -> dict:
    """``{(task, scene, route): {controller: episode line (dict)}}``, suite label checked.

    Every controller is also filed as ``NAME@I``, I the 1-based position of its file, so the
    same controller from two runs (a repeat of one eval) can be paired: ``a=bc@1 b=bc@2``. A
    name found in more than one file keeps only its ``@I`` labels (pairing it by the bare
    name would silently pick one file)."""
    eps: dict = defaultdict(dict)
    suites = set()
    owners: dict = defaultdict(set)
    for i, p in enumerate(paths, 1):
        for n, line in enumerate(read_lines(p), 1):
            if not line.strip():
                continue
            try:
                d = json.loads(line)
                key = (d["task"], int(d["scene"]), int(d["route"]))
                float(d["success"])                 # present and a number
                eps[key][d["controller"]] = d
                eps[key][f"{d['controller']}@{i}"] = d
                owners[d["controller"]].add(i)
                suites.add(d.get("suite", "?"))
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
                raise SystemExit(f"{p}:{n}: not an s2e eval episode line ({e})") from e
    if len(suites) > 1:
        raise SystemExit(f"episodes from different suites: {sorted(suites)}")
    shared = {c for c, files in owners.items() if len(files) > 1}
    for v in eps.values():
        for c in shared & set(v):
            del v[c]
    return dict(eps)


# how an episode ends, first match (envs/sidewalk.py ends one on arrival, leaving the
# walkable area or a fall, else at the step limit; NavBench-MJX counts collisions, never ends
# on them)
ENDINGS = ("success", "arrived, >= 3 collisions", "left the sidewalk", "fell", "timed out")


def ending(d: dict) -> str:
    """Which of ``ENDINGS`` an episode line is (``arrived`` / ``offwalk`` / ``fell`` 0 or 1;
    lines written before a field existed count it as 0)."""
    if d["success"] > 0.5:
        return ENDINGS[0]
    if d.get("arrived", 0.0) > 0.5:
        return ENDINGS[1]
    if d.get("offwalk", 0.0) > 0.5:
        return ENDINGS[2]
    if d.get("fell", 0.0) > 0.5:
        return ENDINGS[3]
    return ENDINGS[4]


def endings(recs: dict, a: str, b: str) -> list[dict]:
    """Per controller (``a``, ``b``) and task (and ``all``), over the episodes both ran: the
    share of each of ``ENDINGS``, the mean distance travelled over the route length and the
    mean steps (``nan`` where the lines lack ``travelled`` / ``path_len``)."""
    rows = []
    for task, keys in by_task([k for k, v in recs.items() if a in v and b in v]):
        for c in (a, b):
            lines = [recs[k][c] for k in keys]
            row = {"task": task, "controller": c, "n": len(lines)}
            ends = [ending(d) for d in lines]
            row.update({e: ends.count(e) / len(lines) for e in ENDINGS})
            dist = [d["travelled"] / max(d["path_len"], 1e-6) for d in lines
                    if "travelled" in d and "path_len" in d]
            row["travelled / route"] = (sum(dist) / len(dist) if len(dist) == len(lines)
                                        else float("nan"))
            steps = [d["steps"] for d in lines if "steps" in d]
            row["steps"] = sum(steps) / len(steps) if len(steps) == len(lines) else float("nan")
            rows.append(row)
    return rows


def by_task(keys: list) -> list[tuple[str, list]]:
    """``(task, its keys)`` for each task present in ``keys`` (``TASKS`` order), then
    ``("all", keys)``."""
    return [(t, [k for k in keys if k[0] == t]) for t in TASKS
            if any(k[0] == t for k in keys)] + [("all", list(keys))]


def compare(eps: dict, a: str, b: str) -> list[dict]:
    """Rows per task (and ``all``) over the episodes both controllers ran."""
    both = [k for k, v in eps.items() if a in v and b in v]
    if not both:
        names = sorted({c for v in eps.values() for c in v})
        bare = [c for c in names if "@" not in c]
        twice = sorted({c.split("@")[0] for c in names if "@" in c} - set(bare))
        hint = (f"; {', '.join(twice)} in more than one file: name it NAME@I (I: the file's "
                f"position)" if {a, b} & set(twice) else "")
        raise SystemExit(f"no episode has both {a!r} and {b!r} (controllers: {bare}{hint})")
    rows = []
    for task, keys in by_task(both):
        sa = [eps[k][a] > 0.5 for k in keys]
        sb = [eps[k][b] > 0.5 for k in keys]
        b_only = sum(y and not x for x, y in zip(sa, sb, strict=True))
        a_only = sum(x and not y for x, y in zip(sa, sb, strict=True))
        rows.append({"task": task, "n": len(keys), f"SR {a}": sum(sa) / len(keys),
                     f"SR {b}": sum(sb) / len(keys), f"{b} only": b_only,
                     f"{a} only": a_only, "p (exact McNemar)": mcnemar_exact(b_only, a_only)})
    return rows


def table(rows: list[dict]) -> str:
    cols = list(rows[0])
    out = ["| " + " | ".join(cols) + " |", "|---|" + "---:|" * (len(cols) - 1)]
    for r in rows:
        out.append("| " + " | ".join(f"{r[c]:.3g}" if isinstance(r[c], float) else str(r[c])
                                     for c in cols) + " |")
    return "\n".join(out) + "\n"


def run(cfg: PairedConfig) -> str:
    """The paired table of ``cfg.b`` against ``cfg.a``, printed and written to the run folder."""
    if not cfg.episodes:
        raise ConfigError("episodes: give the episodes.jsonl files of s2e eval runs")
    if not cfg.a or not cfg.b:
        raise ConfigError("a, b: give the two controllers' labels (a=bc b=full)")
    recs = load_records(cfg.episodes)
    text = (table(compare(successes(recs), cfg.a, cfg.b)) + "\nHow the episodes end (share of the "
            "episodes; distance travelled over the route length; steps per episode):\n\n"
            + table(endings(recs, cfg.a, cfg.b)))
    return report(cfg, "paired.md", text)


def main(argv=None) -> int:
    """``python -m experiments.paired_success EPISODES... a=A b=B [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
