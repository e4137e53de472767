"""Paired tables, final goal (a) vs route goals (b), for each controller: all routes, then the
routes that cross the road and those that do not (the crossing flag of the pinned suite)."""
import json
import pathlib
import sys

from experiments.paired_success import compare, read_lines, table
from s2e_jax.evaluate import pin_path

d = pathlib.Path(sys.argv[1])
crossing = {(e["task"], e["scene"], e["route"]): e["crossing"]
            for e in json.loads(pin_path().read_text())["episodes"]}
rows = {}
for goals in ("final", "route"):
    for line in read_lines(d / f"episodes_{goals}.jsonl"):
        e = json.loads(line)
        key = (e["task"], e["scene"], e["route"])
        rows.setdefault(e["controller"], {}).setdefault(key, {})[goals] = e["success"]
for ctrl, eps in rows.items():
    for name, keep in (("all routes", lambda k: True), ("crossing", lambda k: crossing[k]),
                       ("along one sidewalk", lambda k: not crossing[k])):
        sub = {k: v for k, v in eps.items() if keep(k)}
        print(f"### {ctrl}, {name} ({len(sub) // 4} routes x 4 tasks): final (a) vs route (b)\n")
        print(table(compare(sub, "final", "route")))
