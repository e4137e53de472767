"""Pair the walking quadruped under the new Go2 policy (this folder, 2026-12-21) against the
same controllers on the old Go2 policy (the tables of 2026-12-17 / 2026-12-18, the same
quick-suite episodes): exact McNemar per task, and the SR table of both.

    python results/cpu-2026-12-21/go2-fine/pair_old_new.py > paired_old_new.md
"""
import json
import sys
from collections import defaultdict

sys.path.insert(0, ".")
from experiments.paired_success import compare, read_lines, table  # noqa: E402

D = "results/cpu-2026-12-21/go2-fine"
FILES = {f"{D}/episodes_quadruped_legged.jsonl.gz": "new Go2",
         "results/cpu-2026-12-17/cross-embodiment/episodes.jsonl.gz": "old Go2",
         "results/cpu-2026-12-17/cross-embodiment/episodes_mixed_s4500.jsonl.gz": "old Go2",
         "results/cpu-2026-12-18/more-data-3x-4500/episodes_heldout_three_robots.jsonl.gz":
             "old Go2"}
eps: dict = defaultdict(dict)
for f, which in FILES.items():
    for line in read_lines(f):
        d = json.loads(line)
        if d["robot"] != "quadruped" or d["locomotion"] != "legged":
            continue
        key = (d["task"], int(d["scene"]), int(d["route"]))
        eps[key][f"{d['controller']} ({which})"] = float(d["success"])
        eps[key][f"{d['controller']} ({which}) fell"] = float(d.get("fell", 0.0))
CTRLS = ("bc", "mixed4500", "base3x4500", "expert", "straight")
for ctrl in CTRLS:
    a, b = f"{ctrl} (old Go2)", f"{ctrl} (new Go2)"
    if not any(a in v for v in eps.values()) or not any(b in v for v in eps.values()):
        continue
    print(f"### {ctrl}: new Go2 policy against the old one\n")
    print(table(compare(eps, a, b)))

TASKS = ("empty", "obstacle", "pedestrian", "both")
print("### SR: empty / obstacle / pedestrian / both; all (falls, share of episodes)\n")
print("| controller | old Go2 | new Go2 |\n|---|---|---|")
for ctrl in CTRLS:
    cells = []
    for which in ("old Go2", "new Go2"):
        lab = f"{ctrl} ({which})"
        got = {k: v[lab] for k, v in eps.items() if lab in v}
        if not got:
            cells.append("-")
            continue
        fell = sum(v[lab + " fell"] for v in eps.values() if lab in v) / len(got)
        per = [sum(s for k, s in got.items() if k[0] == t) / sum(k[0] == t for k in got)
               for t in TASKS]
        cells.append(" / ".join(f"{x:.2f}" for x in per)
                     + f"; {sum(got.values()) / len(got):.2f} (falls {fell:.2f})")
    print(f"| {ctrl} | " + " | ".join(cells) + " |")
