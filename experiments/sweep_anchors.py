"""Anchor-count ablation (paper appendix table: 1 / 4 / 8 / 16 / 64 anchors, minADE and mAP).

Launch on the GPU machine (after `s2e collect out=data/sim ...`)::

    python3 -m s2e_jax.cli sweep anchors base.data.sources=data/sim base.steps=20000

Local mode (a CPU, minutes)::

    python3 -m experiments.sweep_anchors --mode local
"""

from __future__ import annotations

import argparse
import dataclasses

from experiments.pretrain_bc import config as pretrain_config
from s2e_jax import sweep


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mode", choices=("local", "gpu"), default="local")
    p.add_argument("--data", default=None)
    a = p.parse_args(argv)
    data = a.data or ("data/sim-local" if a.mode == "local" else "data/sim")
    base = pretrain_config(a.mode, "bc", data)
    counts = (1, 2, 4, 8) if a.mode == "local" else (1, 4, 8, 16, 64)
    return sweep.run(dataclasses.replace(sweep.SweepConfig(), base=base, counts=counts))


if __name__ == "__main__":
    main()
