"""Pool the paired episodes of the two seed pairs (seed 1's scenes offset by 1000) and print
the paired table of jit against base per robot: 208 pairs per robot."""
import json
import sys

from experiments.cross_embodiment import paired_controllers
from experiments.paired_success import read_lines

out, seed0, seed1 = sys.argv[1:4]
episodes = []
for off, path in ((0, seed0), (1000, seed1)):
    for line in read_lines(path):
        e = json.loads(line)
        episodes.append({**e, "scene": e["scene"] + off})
md = paired_controllers(episodes, ["base", "jit"], ["wheeled", "quadruped", "humanoid"])
open(out, "w").write(md)
print(md)
