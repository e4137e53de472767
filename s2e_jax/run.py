"""Run folders: ``runs/<name>-<timestamp>/`` with config.json, TensorBoard events, metrics.jsonl.

``Run`` is the one place a command writes its outputs; ``progress`` is the one progress bar
(tqdm, silent under CI or with ``S2E_QUIET=1``).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import pathlib
from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

import numpy as np

from s2e_jax import config as config_lib
from s2e_jax.parallel import _processes, gathered


class RunResult(NamedTuple):
    """What a training job returns: its run folder and its last logged metrics."""
    dir: pathlib.Path
    metrics: dict[str, float]


def quiet() -> bool:
    """True under CI or when ``S2E_QUIET`` is set: progress bars are hidden."""
    return bool(os.environ.get("CI")) or os.environ.get("S2E_QUIET", "") not in ("", "0")


def progress(iterable: Iterable | None = None, *, total: int | None = None, desc: str = "",
             **kwargs):
    """A tqdm progress bar, disabled under CI / ``S2E_QUIET``."""
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, disable=quiet(), dynamic_ncols=True, **kwargs)


class StopSignal:
    """``with StopSignal(max_minutes) as stop:`` SIGTERM / SIGINT (``timeout``, a scheduler's
    pre-emption, Ctrl-C) set ``stop.requested`` instead of killing the process, so a training
    loop can save a checkpoint and return; a second signal is not caught. Off the main thread
    (where Python cannot install handlers) it catches nothing. ``stop.reason(elapsed_s)``:
    why the loop should end now (the signal, or the ``max_minutes`` time box), else ``""``."""

    SIGNALS = ("SIGTERM", "SIGINT")

    def __init__(self, max_minutes: float = 0.0):
        self.requested: str = ""
        self.max_minutes = max_minutes
        self._old: dict = {}

    def reason(self, elapsed_s: float) -> str:
        if self.requested:
            return self.requested
        if self.max_minutes > 0 and elapsed_s > 60 * self.max_minutes:
            return f"max_minutes={self.max_minutes} reached"
        return ""

    def _handle(self, signum, _frame):
        import signal

        self.requested = signal.Signals(signum).name
        for sig, old in self._old.items():      # a second signal acts as before
            signal.signal(sig, old)

    def __enter__(self) -> StopSignal:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                sig = getattr(signal, name)
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


def free_compiled() -> None:
    """Drop every compiled program (``jax.clear_caches``) between the stages of a pipeline
    that never reuse each other's: on a CPU each live executable holds memory maps per
    kernel, and a process that keeps a whole pipeline's can pass Linux's vm.max_map_count
    (65,530 by default) and segfault in the next compile.

    The training jobs also call it first, so they trace and lower as a fresh process does: a
    program lowered again in a process that already holds traces gets other private function
    names, misses the persistent compilation cache and compiles again (a resume, or the next
    run of a sweep or experiment, in the same process). Evaluation keeps its programs
    (``evaluate._suite_fn``) for the next suite of the same driver."""
    import jax

    jax.clear_caches()


def _scalar(v: Any) -> float | None:
    try:
        a = np.asarray(v)
    except Exception:  # noqa: BLE001 - non-numeric metrics are skipped
        return None
    if a.size != 1 or a.dtype.kind not in "biuf":
        return None
    return float(a.reshape(()))


def _new_directory(root: str | os.PathLike, name: str) -> pathlib.Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    directory = pathlib.Path(root) / f"{name}-{stamp}"
    n = 1
    while directory.exists():
        directory = pathlib.Path(root) / f"{name}-{stamp}-{n}"
        n += 1
    return directory


class RunInUseError(RuntimeError):
    """Another process holds the run folder (its ``.lock``)."""


def _lock(directory: pathlib.Path):
    """An exclusive, non-blocking lock on ``directory/.lock`` held by the returned file
    (released when it is closed or the process dies)."""
    import fcntl

    f = open(directory / ".lock", "a+")  # noqa: SIM115 - held for the run's lifetime
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        holder = f.read().strip() or "another process"
        f.close()
        raise RunInUseError(f"run folder {directory} is in use by {holder}; wait for it to "
                            f"finish, or resume into a copy") from None
    f.truncate(0)
    f.write(f"pid {os.getpid()}\n")
    f.flush()
    return f


class Run:
    """One run folder. ``log(step, metrics)`` writes TensorBoard scalars and a JSONL line.

    In a ``jax.distributed`` run every process gets process 0's folder (the checkpoints go
    there jointly) and only process 0 writes config.json, metrics.jsonl and TensorBoard.

    A resumed run (``directory`` holding a config.json) keeps its config.json until the job
    calls :meth:`confirm` (after its checkpoint accepted the new config): a refused resume
    leaves the run as it was."""

    def __init__(self, root: str | os.PathLike, name: str, cfg: Any, *,
                 directory: str | os.PathLike | None = None, tensorboard: bool = True):
        index, count = _processes()
        self.primary = index == 0
        if directory is None:
            directory = _new_directory(root, name) if self.primary else ""
            if count > 1:
                directory = gathered(str(directory))[0]
        self.dir = pathlib.Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.cfg = cfg
        self._jsonl = self._tb = None
        self._unconfirmed = (self.dir / "config.json").exists()
        self._lock = None
        if not self.primary:
            return
        self._lock = _lock(self.dir)      # two processes writing one run: the second is refused
        if not self._unconfirmed:
            config_lib.save_json(cfg, self.dir / "config.json")
        self._jsonl = open(self.dir / "metrics.jsonl", "a", buffering=1)  # noqa: SIM115
        if tensorboard:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(logdir=str(self.dir / "tb"), flush_secs=10)

    def confirm(self) -> None:
        """Write this run's config.json over a resumed run's (call once the checkpoint has
        been restored into the new config's shapes)."""
        if self.primary and self._unconfirmed:
            config_lib.save_json(self.cfg, self.dir / "config.json")
        self._unconfirmed = False

    @property
    def checkpoint_dir(self) -> pathlib.Path:
        return self.dir / "checkpoints"

    def log(self, step: int, metrics: Mapping[str, Any]) -> dict[str, float]:
        """Log scalar metrics at ``step``; non-finite values are kept as strings in JSONL."""
        row: dict[str, Any] = {"step": int(step)}
        scalars = {}
        for k, v in metrics.items():
            x = _scalar(v)
            if x is None:
                continue
            scalars[k] = x
            row[k] = x if math.isfinite(x) else str(x)
            if self._tb is not None:
                self._tb.add_scalar(k, x, int(step))
        if self._jsonl is not None:
            self._jsonl.write(json.dumps(row) + "\n")
        return scalars

    def path(self, *parts: str) -> pathlib.Path:
        p = self.dir.joinpath(*parts)
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None
        if self._jsonl is not None and not self._jsonl.closed:
            self._jsonl.close()
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_metrics(directory: str | os.PathLike) -> list[dict[str, Any]]:
    """All rows of a run's metrics.jsonl."""
    path = pathlib.Path(directory) / "metrics.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
