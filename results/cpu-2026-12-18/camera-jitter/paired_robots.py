"""Paired (exact McNemar) base vs jit per robot and task from a cross-embodiment episodes.jsonl."""
import collections
import json
import sys

from experiments.paired_success import mcnemar_exact

rows = [json.loads(line) for line in open(sys.argv[1])]
by = collections.defaultdict(dict)
for r in rows:
    by[(r["robot"], r["task"], r["scene"], r["route"])][r["controller"]] = r
for robot in ("wheeled", "quadruped", "humanoid"):
    line, tot = [], collections.Counter()
    for t in ("empty", "obstacle", "pedestrian", "both"):
        ks = [k for k in by if k[0] == robot and k[1] == t and len(by[k]) == 2]
        s = {c: int(sum(bool(by[k][c]["success"]) for k in ks)) for c in ("base", "jit")}
        jo = int(sum(bool(by[k]["jit"]["success"]) and not bool(by[k]["base"]["success"]) for k in ks))
        bo = int(sum(bool(by[k]["base"]["success"]) and not bool(by[k]["jit"]["success"]) for k in ks))
        tot.update(base=s["base"], jit=s["jit"], n=len(ks), jo=jo, bo=bo,
                   fb=int(sum(bool(by[k]["base"]["fell"]) for k in ks)),
                   fj=int(sum(bool(by[k]["jit"]["fell"]) for k in ks)))
        line.append(f"{t} {s['base'] / len(ks):.2f} -> {s['jit'] / len(ks):.2f} "
                    f"({jo} / {bo}, p = {mcnemar_exact(jo, bo):.3f})")
    n = tot["n"]
    print(f"{robot}: all {tot['base'] / n:.2f} -> {tot['jit'] / n:.2f}, jit only {tot['jo']}, "
          f"base only {tot['bo']}, p = {mcnemar_exact(tot['jo'], tot['bo']):.4f}, n = {n}, "
          f"falls {tot['fb']} / {tot['fj']}")
    print("   " + "; ".join(line))
