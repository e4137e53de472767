"""Shared test set-up: CPU only, a persistent compilation cache in a temp folder, quiet progress."""

import gc
import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("S2E_QUIET", "1")
# compiling dominates the suite (tiny shapes, short runs): LLVM at -O0, and XLA's CPU loop
# emitters instead of its fusion emitters (an env rollout compiles in 10 s instead of 25 s,
# BENCHMARKS.md "Test suite"). Subprocesses of the tests inherit these: append to them.
os.environ["XLA_FLAGS"] = " ".join(
    [os.environ.get("XLA_FLAGS", ""), "--xla_backend_optimization_level=0",
     "--xla_cpu_use_fusion_emitters=false"]).strip()

import jax  # noqa: E402
import pytest  # noqa: E402

# one cache for both xdist workers and the subprocesses the tests start (through the
# environment); an entry read while it is still being written fails its zlib check and is
# recompiled (jax/_src/compiler.py `_cache_read`)
_CACHE = os.path.join(tempfile.gettempdir(), "s2e-jax-test-compile-cache")
for _name, _value in (("jax_compilation_cache_dir", _CACHE),
                      ("jax_persistent_cache_min_compile_time_secs", 0.5),
                      ("jax_persistent_cache_min_entry_size_bytes", 0)):
    jax.config.update(_name, _value)
    os.environ.setdefault(_name.upper(), str(_value))


# Seconds per test file in a cold `make test` (2-core CPU, 2026-12-18, `--durations=0`):
# `make test` runs whole files on its two workers (`--dist loadfile --no-loadscope-reorder`)
# in this order, longest first, so that no long file starts when the other worker is nearly
# done; files not listed follow in collection order. Only the order depends on these.
FILE_SECONDS = {
    "test_multihost.py": 528, "test_bc_vs_full.py": 391, "test_locomotion.py": 330,
    "test_finetune.py": 293, "test_navbench.py": 206, "test_envs.py": 196,
    "test_data_parallel.py": 188, "test_demo.py": 171, "test_pretrain.py": 137,
    "test_ppo_rollout.py": 110, "test_anchors_collect.py": 69, "test_effnet.py": 61,
    "test_robots.py": 56, "test_deploy.py": 51, "test_social.py": 34,
    "test_path_tracking.py": 32, "test_experiments_cli.py": 32, "test_jitter_coverage.py": 28,
    "test_cross_embodiment.py": 28, "test_augment.py": 24, "test_ppo.py": 21,
    "test_model.py": 20}


def pytest_collection_modifyitems(config, items):
    """Longest files first (``FILE_SECONDS``); a stable sort keeps each file's own order."""
    items.sort(key=lambda item: -FILE_SECONDS.get(item.path.name, 0))


def _log_compiles(path: str) -> None:
    """``S2E_COMPILE_LOG=FILE make test``: one JSON line per XLA compile of this process
    (test id, program, seconds; persistent-cache loads included) appended to FILE, for
    ``python tests/compile_report.py FILE``. Programs compiled in subprocesses are not seen."""
    import json
    import logging
    import re

    pattern = re.compile(r"Finished (XLA compilation of|tracing|jaxpr to MLIR module "
                         r"conversion) (\S+).* in ([0-9.e-]+) sec")
    stage = {"XLA compilation of": "compile", "tracing": "trace",
             "jaxpr to MLIR module conversion": "lower"}

    class _Handler(logging.Handler):
        def emit(self, record):
            m = pattern.search(record.getMessage())
            if m:
                test = os.environ.get("PYTEST_CURRENT_TEST", "").rsplit(" ", 1)[0]
                line = json.dumps(dict(test=test, stage=stage[m[1]], fun=m[2],
                                       secs=float(m[3])))
                with open(path, "a") as f:
                    f.write(line + "\n")

    jax.config.update("jax_log_compiles", True)
    logging.getLogger("jax._src.dispatch").addHandler(_Handler())   # all three stages


if os.environ.get("S2E_COMPILE_LOG"):
    _log_compiles(os.environ["S2E_COMPILE_LOG"])


@pytest.fixture(scope="module", autouse=True)
def _free_executables():
    """Drop every compiled executable after each test file. A live CPU executable holds
    about three memory maps per kernel it links (thousands for an env rollout); a worker that
    keeps all of them passes Linux's default vm.max_map_count (65,530) late in the suite, and
    the next link segfaults (seen in XLA's deserialisation of a cache entry). Cached
    functions that a later file needs come back from the persistent cache."""
    from s2e_jax.run import free_compiled

    yield
    free_compiled()
    gc.collect()


@pytest.fixture
def tmp_run_root(tmp_path):
    """A fresh folder for run directories."""
    return tmp_path / "runs"


@pytest.fixture
def cuda_export(monkeypatch):
    """``cuda_export(fn, *args) -> MLIR text``: ``jax.jit(fn)`` exported for CUDA on this
    CPU with our Pallas kernels lowered for Triton, not interpreted (their custom calls let
    through). Skips only where this jaxlib has no Triton lowering at all."""
    import jax

    from s2e_jax.models import block_attention

    monkeypatch.setattr(block_attention, "_interpret", lambda: False)
    triton = jax.export.DisabledSafetyCheck.custom_call("__gpu$xla.gpu.triton")

    def export(fn, *args):
        try:
            out = jax.export.export(jax.jit(fn), platforms=["cuda"],
                                    disabled_checks=[triton])(*args)
        except ValueError as e:
            if "Cannot lower pallas_call on platform" in str(e):
                pytest.skip(f"this jaxlib cannot lower Pallas for a GPU: {e}")
            raise
        return out.mlir_module()

    return export


@pytest.fixture(scope="session")
def exported(tmp_path_factory):
    """A 'pretrained' tiny BC policy (4 anchors, random weights) in the export format ->
    (path, params)."""
    import dataclasses

    import jax.numpy as jp
    import numpy as np

    from s2e_jax.checkpoint import export_policy
    from s2e_jax.config import to_dict
    from s2e_jax.models.config import named
    from s2e_jax.models.policy import S2EPolicy

    model = dataclasses.replace(named("tiny"), num_anchors=4)
    s = model.image_size
    obs = dict(frames=jp.zeros((1, model.context + 1, s, s, 3), jp.uint8),
               goal_point=jp.zeros((1, 2)), goal_image=jp.zeros((1, s, s, 3), jp.uint8))
    anchors = np.array([[4.0, 0.0], [3.0, 2.0], [3.0, -2.0], [1.0, 0.0]], np.float32)
    params = S2EPolicy(model).init(jax.random.PRNGKey(3), obs, anchors, jp.array([3]))["params"]
    path = tmp_path_factory.mktemp("pol") / "policy.msgpack"
    export_policy(path, {"params": jax.device_get(params), "anchors": anchors},
                  {"model": to_dict(model), "step": 0})
    return str(path), params
