"""Pair the humanoid on its legs (this folder) against the same policies' episodes on the
wheeled robot, the walking quadruped and the humanoid's planar base (the tables of 2026-12-17 /
2026-12-18, the same quick-suite episodes): exact McNemar per task.

    python results/cpu-2026-12-21/cross-embodiment-humanoid/pair_robots.py > paired_robots.md
"""
import json
import sys
from collections import defaultdict

sys.path.insert(0, ".")
from experiments.paired_success import compare, read_lines, table  # noqa: E402

D = "results/cpu-2026-12-21/cross-embodiment-humanoid"
FILES = [f"{D}/episodes_humanoid_legged.jsonl.gz",
         "results/cpu-2026-12-17/cross-embodiment/episodes.jsonl.gz",
         "results/cpu-2026-12-17/cross-embodiment/episodes_mixed_s4500.jsonl.gz",
         "results/cpu-2026-12-18/more-data-3x-4500/episodes_heldout_three_robots.jsonl.gz"]
eps: dict = defaultdict(dict)
for f in FILES:
    for line in read_lines(f):
        d = json.loads(line)
        label = f"{d['controller']} {d['robot']} ({d['locomotion']})"
        eps[(d["task"], int(d["scene"]), int(d["route"]))][label] = float(d["success"])
legs = "humanoid (legged)"
for ctrl in ("bc", "mixed4500", "base3x4500", "expert", "straight"):
    for other in ("wheeled (ideal)", "quadruped (legged)", "humanoid (ideal)"):
        a, b = f"{ctrl} {other}", f"{ctrl} {legs}"
        if not any(a in v for v in eps.values()):
            continue
        print(f"### {ctrl}: {legs} against {other}\n")
        print(table(compare(eps, a, b)))

# the table: SR per task (empty / obstacle / pedestrian / both; all) per controller and robot
TASKS = ("empty", "obstacle", "pedestrian", "both")
ROBOTS = ("wheeled (ideal)", "quadruped (legged)", "humanoid (ideal)", legs)
print("### SR: empty / obstacle / pedestrian / both; all\n")
print("| controller | " + " | ".join(ROBOTS) + " |\n|---|" + "---|" * len(ROBOTS))
for ctrl in ("bc", "mixed4500", "base3x4500", "expert", "straight"):
    cells = []
    for r in ROBOTS:
        lab = f"{ctrl} {r}"
        got = {k: v[lab] for k, v in eps.items() if lab in v}
        if not got:
            cells.append("-")
            continue
        per = [sum(s for k, s in got.items() if k[0] == t) / sum(k[0] == t for k in got)
               for t in TASKS]
        cells.append(" / ".join(f"{x:.2f}" for x in per) + f"; {sum(got.values()) / len(got):.2f}")
    print(f"| {ctrl} | " + " | ".join(cells) + " |")
