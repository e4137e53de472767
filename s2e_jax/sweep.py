"""``s2e sweep anchors``: pretrain with 1, 4, 8, 16, 64 anchors; minADE / mAP table and plot.

Every run shares the data, steps and evaluation; only ``model.num_anchors`` changes (one
anchor is the S2E-BC-Single variant). Results: ``anchors.md``, ``anchors.csv``,
``anchors.png`` in the sweep's run folder, one pretraining run folder per count inside it.
"""

from __future__ import annotations

import dataclasses
import json

from s2e_jax import parallel, pretrain
from s2e_jax.pretrain import PretrainConfig
from s2e_jax.pretrain import presets as pretrain_presets
from s2e_jax.run import Run


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    name: str = "sweep-anchors"
    out_dir: str = "runs"
    counts: tuple[int, ...] = (1, 4, 8, 16, 64)
    base: PretrainConfig = pretrain_presets()["small"]


def presets() -> dict[str, SweepConfig]:
    base = SweepConfig()
    tiny = pretrain_presets()["tiny"]
    return {"small": base, "tiny": dataclasses.replace(base, counts=(1, 2, 4), base=tiny)}


def run(cfg: SweepConfig) -> list[dict]:
    parallel.start_distributed(cfg.base.distributed)   # before the sweep's folder is agreed on
    rows = []
    with Run(cfg.out_dir, cfg.name, cfg) as run_:
        for m in cfg.counts:
            model = dataclasses.replace(cfg.base.model, num_anchors=m,
                                        variant="single" if m == 1 else cfg.base.model.variant)
            sub = dataclasses.replace(cfg.base, name=f"anchors-{m}", out_dir=str(run_.dir),
                                      model=model, anchors="", resume="")
            last = pretrain.run(sub).metrics
            row = {"anchors": m, "min_ade_m": last["eval/min_ade_m"],
                   "min_fde_m": last["eval/min_fde_m"], "map": last["eval/map"],
                   "mode_acc": last["eval/mode_acc"], "p_max": last["eval/p_max"]}
            rows.append(row)
            run_.log(m, {f"sweep/{k}": v for k, v in row.items()})
        if not run_.primary:
            return rows
        table = ["| # anchors | minADE (m) | minFDE (m) | mAP | argmax = assigned mode | "
                 "argmax weight |", "|---:|---:|---:|---:|---:|---:|"]
        table += [f"| {r['anchors']} | {r['min_ade_m']:.3f} | {r['min_fde_m']:.3f} | "
                  f"{r['map']:.3f} | {r['mode_acc']:.3f} | {r['p_max']:.3f} |" for r in rows]
        run_.path("anchors.md").write_text("\n".join(table) + "\n")
        cols = list(rows[0])
        run_.path("anchors.csv").write_text(",".join(cols) + "\n" + "".join(
            ",".join(str(r[c]) for c in cols) + "\n" for r in rows))
        run_.path("anchors.json").write_text(json.dumps(rows, indent=2))
        _plot(rows, run_.path("anchors.png"))
        print("\n".join(table))
    return rows


def _plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(8, 3))
    m = [r["anchors"] for r in rows]
    ax[0].plot(m, [r["min_ade_m"] for r in rows], "o-")
    ax[0].set_ylabel("minADE (m)")
    ax[1].plot(m, [r["map"] for r in rows], "o-", color="tab:green")
    ax[1].set_ylabel("mAP")
    for a in ax:
        a.set_xscale("log", base=2)
        a.set_xlabel("# anchors")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
