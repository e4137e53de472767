"""The host loop of the training jobs (``s2e pretrain``, ``s2e finetune``): the run folder,
the checkpoints, the stop signal, resume, the progress bar and the agreed stop.

``with HostLoop(cfg, "pretrain", "step") as loop:`` opens ``Run``, ``Checkpointer`` and
``StopSignal``; a job builds its state, ``loop.restore(target)``, ``loop.confirm()``, then
``for step in loop.steps(start, total):`` runs its step, ``loop.log``, ``loop.stop_reason``,
``loop.save`` when ``due``, and returns ``loop.result(last)``.
"""

from __future__ import annotations

import contextlib
import pathlib
from collections.abc import Iterable, Mapping
from typing import Any

import jax

from s2e_jax.checkpoint import Checkpointer, Restored
from s2e_jax.config import to_dict
from s2e_jax.parallel import agreed
from s2e_jax.run import Run, RunResult, StopSignal, progress


def due(step: int, every: int, final: bool = False) -> bool:
    """A cadence: every ``every`` steps, and on the ``final`` one."""
    return step % every == 0 or final


class HostLoop:
    """Run folder + checkpoints + stop signal of one training job named ``job`` (the progress
    bar's and the messages' name), counting in ``unit`` (``"step"``, ``"iteration"``).

    ``cfg`` gives ``out_dir``, ``name``, ``resume`` (a run folder to go on in), ``keep`` and
    ``max_minutes``; ``keep_every`` also keeps every such step."""

    run: Run
    ckpt: Checkpointer
    stop: StopSignal

    def __init__(self, cfg: Any, job: str, unit: str, *, keep_every: int | None = None):
        self.cfg, self.job, self.unit, self.keep_every = cfg, job, unit, keep_every
        self._stack = contextlib.ExitStack()
        self._restored: Restored | None = None

    def __enter__(self) -> HostLoop:
        cfg = self.cfg
        with self._stack as stack:
            run_dir = pathlib.Path(cfg.resume) if cfg.resume else None
            self.run = stack.enter_context(Run(cfg.out_dir, cfg.name, cfg, directory=run_dir))
            self.ckpt = stack.enter_context(Checkpointer(
                self.run.checkpoint_dir, max_to_keep=cfg.keep, keep_every=self.keep_every))
            self.stop = stack.enter_context(StopSignal(cfg.max_minutes))
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc: Any) -> bool | None:
        return self._stack.__exit__(*exc)

    def restore(self, target: Any) -> Restored | None:
        """The latest checkpoint restored into ``target``'s shapes (resume), else None."""
        if self.ckpt.latest_step() is None:
            return None
        self._restored = self.ckpt.restore(target)
        return self._restored

    def confirm(self) -> None:
        """Say where a resumed run goes on, and write the new config.json (``Run.confirm``)."""
        if self._restored is not None:
            print(f"resumed {self.run.dir} at {self.unit} {self._restored.step}")
        self.run.confirm()

    def steps(self, start: int, total: int) -> Iterable[int]:
        """``start + 1 .. total`` under the job's progress bar."""
        return progress(range(start + 1, total + 1), total=total, initial=start, desc=self.job)

    def log(self, step: int, metrics: Mapping[str, Any]) -> dict[str, float]:
        """``Run.log``: the logged scalars."""
        return self.run.log(step, metrics)

    def stop_reason(self, elapsed_s: float, agree: bool = True) -> str:
        """Why the loop ends now (signal or time box), else ``""``; several processes agree on
        process 0's reason when ``agree``, and do not stop otherwise."""
        why = self.stop.reason(elapsed_s)
        if agree:
            return agreed(why)
        return "" if jax.process_count() > 1 else why

    def save(self, step: int, state: Any, data_state: dict | None = None) -> None:
        """Checkpoint ``state`` (and the data iterators' ``data_state``) with the config."""
        self.ckpt.save(step, state, config=to_dict(self.cfg), data_state=data_state)

    def result(self, last: dict[str, float]) -> RunResult:
        """Say the job is done -> the run folder and its ``last`` metrics."""
        print(f"{self.job} done: {self.run.dir}")
        return RunResult(self.run.dir, last)
