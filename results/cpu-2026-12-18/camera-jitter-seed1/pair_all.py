"""Merge the cross-embodiment episodes of several runs (renaming controllers) and print
paired tables of every controller against a reference, per robot."""
import json
import sys

from experiments.cross_embodiment import paired_controllers
from experiments.paired_success import read_lines

# args: OUT REF LABEL=FILE:CONTROLLER ...
out, ref, specs = sys.argv[1], sys.argv[2], sys.argv[3:]
episodes, labels = [], []
for s in specs:
    label, rest = s.split("=", 1)
    path, ctrl = rest.rsplit(":", 1)
    labels.append(label)
    for line in read_lines(path):
        e = json.loads(line)
        if e["controller"] == ctrl:
            episodes.append({**e, "controller": label})
order = [ref] + [x for x in labels if x != ref]
md = paired_controllers(episodes, order, ["wheeled", "quadruped", "humanoid"])
open(out, "w").write(md)
print(md)
