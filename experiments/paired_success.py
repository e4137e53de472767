"""Paired success of two controllers on the same NavBench-MJX episodes (exact McNemar test).

    python -m experiments.paired_success runs/navbench-<stamp>/episodes.jsonl \\
        [more episodes.jsonl ...] --a bc --b full [--out paired.md]

Every ``s2e eval`` run writes one line per episode; runs of the same suite (and split) share
the episodes (scene, route, task), so two controllers can come from one run or two. Per task
and pooled: ``b_only`` (episodes only B succeeds in), ``a_only``, and the two-sided exact
binomial p-value of b_only against a_only (McNemar's exact test; the episodes both or
neither succeed in carry no information about the difference).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
from collections import defaultdict

from envs.config import TASKS


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact p-value of ``b`` vs ``c`` discordant pairs (binomial, p = 1/2)."""
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def load(paths) -> dict:
    """``{(task, scene, route): {controller: success}}`` with the suite label checked."""
    eps: dict = defaultdict(dict)
    suites = set()
    for p in paths:
        for n, line in enumerate(pathlib.Path(p).read_text().splitlines(), 1):
            if not line.strip():
                continue
            try:
                d = json.loads(line)
                key = (d["task"], int(d["scene"]), int(d["route"]))
                eps[key][d["controller"]] = float(d["success"])
                suites.add(d.get("suite", "?"))
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
                raise SystemExit(f"{p}:{n}: not an s2e eval episode line ({e})") from e
    if len(suites) > 1:
        raise SystemExit(f"episodes from different suites: {sorted(suites)}")
    return eps


def compare(eps: dict, a: str, b: str) -> list[dict]:
    """Rows per task (and ``all``) over the episodes both controllers ran."""
    both = [k for k, v in eps.items() if a in v and b in v]
    if not both:
        raise SystemExit(f"no episode has both {a!r} and {b!r} "
                         f"(controllers: {sorted({c for v in eps.values() for c in v})})")
    rows = []
    for task in [t for t in TASKS if any(k[0] == t for k in both)] + ["all"]:
        keys = [k for k in both if task in ("all", k[0])]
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


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("episodes", nargs="+", help="episodes.jsonl files of s2e eval runs")
    ap.add_argument("--a", required=True, help="the baseline controller's label")
    ap.add_argument("--b", required=True, help="the compared controller's label")
    ap.add_argument("--out", default="", help="also write the table to this file")
    args = ap.parse_args(argv)
    text = table(compare(load(args.episodes), args.a, args.b))
    print(text)
    if args.out:
        pathlib.Path(args.out).write_text(text)
    return text


if __name__ == "__main__":
    main()
