"""Does `color_jitter` cover the held-out palettes? A model-free check on camera frames
(CPU, about two minutes).

    python -m experiments.jitter_coverage [strengths=0,0.1,0.2,0.3,0.5] [scenes=26] \\
        [out=coverage.md]

Frames: the first camera frame of every NavBench-MJX episode (``scenes`` streets x 4
routes x 4 tasks) in the train styles (the reference), in the train styles of as many other
streets (in-distribution queries) and in the held-out styles (the benchmark's episodes).
Descriptor: the mean colour of each cell of a 4 x 4 grid (48 numbers in [0, 1]). For each
strength the reference frames are jittered (``draws`` transforms each, s2e_jax/augment.py);
per query frame, the distance to its nearest jittered reference. Reported:

- ``d_in`` / ``d_out``: median nearest distance of the in-distribution / held-out queries
  (the in-distribution queries jittered at the same strength, as training would see them);
- ``covered``: the share of held-out frames whose nearest distance is within the 95th
  percentile of the in-distribution ones (0.95 would mean "as close as unseen train frames").

Colour is all it can see: the held-out styles also change widths and obstacle sizes, which
no photometric transform reaches. The table goes to ``runs/jitter-coverage-<stamp>/coverage.md``
beside its config.json (and to ``out``, if given).
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from envs.sidewalk import SidewalkEnv
from experiments import report
from s2e_jax import augment, cli, evaluate


@dataclasses.dataclass(frozen=True)
class JitterCoverageConfig:
    name: str = "jitter-coverage"
    out_dir: str = "runs"
    strengths: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.5)   # color_jitter strengths
    scenes: int = 26                    # streets of the reference (and of each query set)
    draws: int = 4                      # jitter transforms of each reference frame
    out: str = ""                       # also write the table to this file


def presets() -> dict[str, JitterCoverageConfig]:
    return {"default": JitterCoverageConfig()}


COMMAND = cli.Command("experiments.jitter_coverage", __doc__.split("\n")[0],
                      "experiments.jitter_coverage:presets", "experiments.jitter_coverage:run")


def frames(split: str, scenes: int) -> tuple[np.ndarray, np.ndarray]:
    """The first camera frame of each suite episode of streets ``0 .. scenes - 1`` in
    ``split``'s styles -> (uint8 [N, H, W, 3], each frame's street [N])."""
    import jax

    eps = evaluate.suite(evaluate.NavBenchConfig(scenes=scenes))
    env = SidewalkEnv(evaluate.bench_env(split=split))
    state = jax.jit(jax.vmap(env.reset_to))(
        *(eps[k] for k in ("scene_key", "route_key", "task", "rng")))
    return np.asarray(state.obs["frames"][:, -1]), eps["scene"]


def descriptor(images: np.ndarray, grid: int = 4) -> np.ndarray:
    """uint8 [N, H, W, 3] -> [N, grid * grid * 3] mean colours of a grid x grid tiling."""
    n, h, w, _ = images.shape
    x = images.astype(np.float64).reshape(n, grid, h // grid, grid, w // grid, 3) / 255.0
    return x.mean((2, 4)).reshape(n, -1)


def nearest(queries: np.ndarray, refs: np.ndarray) -> np.ndarray:
    """Distance of each query [Q, D] to its nearest reference [R, D] -> [Q]."""
    d2 = (queries ** 2).sum(1)[:, None] - 2 * queries @ refs.T + (refs ** 2).sum(1)[None]
    return np.sqrt(np.maximum(d2.min(1), 0.0))


def jittered(images: np.ndarray, strength: float, draws: int, seed: int) -> np.ndarray:
    """``draws`` colour transforms of each image -> uint8 [draws * N, H, W, 3]."""
    import jax
    import jax.numpy as jp

    out = []
    for i in range(draws):
        p = augment.color_params(jax.random.PRNGKey(seed * 1000 + i), len(images), strength)
        out.append(np.asarray(augment.apply_color(jp.asarray(images)[:, None], p))[:, 0])
    return np.concatenate(out)


def coverage(strengths=(0.0, 0.1, 0.2, 0.3, 0.5), scenes: int = 26, draws: int = 4) -> str:
    """The Markdown table of d_in / d_out / covered per strength."""
    train, street = frames("train", 2 * scenes)       # one compile for both train sets
    ref, query_in = train[street < scenes], train[street >= scenes]
    query_out = descriptor(frames("heldout", scenes)[0])
    lines = [f"jitter coverage: {len(ref)} train-style reference frames x {draws} draws, "
             f"{len(query_in)} train-style and {len(query_out)} held-out queries", "",
             "| color_jitter | d_in (median) | d_in (p95) | d_out (median) | covered |",
             "|---:|---:|---:|---:|---:|"]
    for s in strengths:
        refs = descriptor(jittered(ref, s, draws, seed=1))
        d_in = nearest(descriptor(jittered(query_in, s, 1, seed=2)), refs)
        d_out = nearest(query_out, refs)
        p95 = np.percentile(d_in, 95)
        lines.append(f"| {s:g} | {np.median(d_in):.3f} | {p95:.3f} | {np.median(d_out):.3f} | "
                     f"{(d_out <= p95).mean():.2f} |")
    return "\n".join(lines)


def run(cfg: JitterCoverageConfig) -> str:
    table = coverage(cfg.strengths, cfg.scenes, cfg.draws)
    return report(cfg, "coverage.md", table)


def main(argv=None) -> int:
    """``python -m experiments.jitter_coverage [--preset P] [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
