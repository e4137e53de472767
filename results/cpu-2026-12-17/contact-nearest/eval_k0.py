"""The quick-suite eval of RESULTS.md with the chassis tested against every slot
(env.contact_nearest=0, the reference): `s2e eval` builds its env itself, so this wraps
closed_loop.eval_env. Run from the repository root with the project's venv."""
import dataclasses
import sys

from s2e_jax import cli, closed_loop

_orig = closed_loop.eval_env


def eval_env(*a, **k):
    return dataclasses.replace(_orig(*a, **k), contact_nearest=0)


closed_loop.eval_env = eval_env
sys.exit(cli.main(["eval", "--preset", "quick", "references=expert,straight", "plots_per_task=0",
                   "out_dir=/tmp/cn/ev", "name=k0"]))
