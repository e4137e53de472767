"""Where a test run spends its compile time: ``python tests/compile_report.py FILE [N]``
over the JSON lines that ``S2E_COMPILE_LOG=FILE make test`` wrote (tests/conftest.py).
Prints the N costliest tests and programs (seconds of XLA compile, trace and lowering)."""

from __future__ import annotations

import collections
import json
import sys


def report(path: str, top: int = 25) -> str:
    rows = [json.loads(x) for x in open(path) if x.strip()]
    total = collections.Counter()
    by_test = collections.defaultdict(collections.Counter)
    by_fun = collections.defaultdict(lambda: [0.0, 0])
    for r in rows:
        total[r["stage"]] += r["secs"]
        by_test[r["test"]][r["stage"]] += r["secs"]
        if r["stage"] == "compile":
            by_fun[r["fun"]][0] += r["secs"]
            by_fun[r["fun"]][1] += 1
    out = ["stage seconds: " + ", ".join(f"{k} {v:.0f}" for k, v in total.most_common()), "",
           "| test | compile s | trace s | lower s |", "|---|---|---|---|"]
    order = sorted(by_test.items(), key=lambda kv: -sum(kv[1].values()))[:top]
    out += [f"| {t or '(collection)'} | {c['compile']:.0f} | {c['trace']:.0f} | "
            f"{c['lower']:.0f} |" for t, c in order]
    out += ["", "| program | compiles | compile s |", "|---|---|---|"]
    funs = sorted(by_fun.items(), key=lambda kv: -kv[1][0])[:top]
    out += [f"| {f} | {n} | {s:.0f} |" for f, (s, n) in funs]
    return "\n".join(out)


if __name__ == "__main__":
    print(report(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 25))
