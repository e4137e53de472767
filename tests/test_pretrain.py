"""AGDM pretraining at a tiny size: loss goes down, exact resume, export round trip."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

from s2e_jax import cli, parallel, pretrain
from s2e_jax.config import ConfigError
from s2e_jax.data import bench as data_bench
from s2e_jax.data.loader import LoaderConfig
from s2e_jax.export import ExportConfig
from s2e_jax.export import run as export_run
from s2e_jax.restore import load_exported

pytestmark = pytest.mark.slow   # job-level: `make test-fast` skips this file


@pytest.fixture(scope="session")
def shards_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("pre") / "syn"
    return data_bench.synthetic(str(d), n=6, steps=24, size=16)


def _cfg(shards_dir, tmp_path, **kw):
    base = pretrain.presets()["tiny"]
    data = LoaderConfig(sources=(shards_dir,), batch_size=4, threads=2)
    return dataclasses.replace(base, data=data, out_dir=str(tmp_path), **kw)




def test_resume_is_exact_and_export_round_trips(shards_dir, tmp_path):
    cfg = _cfg(shards_dir, tmp_path / "a", steps=6, checkpoint_every=3, eval_every=6,
               log_every=1)
    last = pretrain.run(cfg).metrics
    assert np.isfinite(last["loss/total"]) and 0.0 <= last["eval/map"] <= 1.0
    (run_a,) = (tmp_path / "a").iterdir()
    # the same run stopped at step 3, then resumed to step 6
    cfg_b = dataclasses.replace(cfg, out_dir=str(tmp_path / "b"), steps=3)
    pretrain.run(cfg_b)
    (run_b,) = (tmp_path / "b").iterdir()
    pretrain.run(dataclasses.replace(cfg_b, steps=6, resume=str(run_b)))
    # `s2e pretrain resume=RUN` alone takes the run's config; a resume the checkpoint
    # refuses (another model shape) exits 2 with one line and leaves config.json as it was
    saved = (run_b / "config.json").read_text()
    d = cfg.model.d_model
    assert cli.main(["pretrain", f"resume={run_b}", f"model.d_model={2 * d}"]) == 2
    assert (run_b / "config.json").read_text() == saved
    assert cli.main(["pretrain", f"resume={run_b}", "steps=6"]) == 0     # nothing left to do
    assert json.loads((run_b / "config.json").read_text())["model"]["d_model"] == d
    out_a = export_run(ExportConfig(run=str(run_a), out=str(tmp_path / "a.msgpack")))
    out_b = export_run(ExportConfig(run=str(run_b), out=str(tmp_path / "b.msgpack")))
    pa, anchors_a, mcfg = load_exported(out_a)
    pb, _, _ = load_exported(out_b)
    for x, y in zip(jax.tree.leaves(pa), jax.tree.leaves(pb), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert mcfg == cfg.model and anchors_a.shape == (cfg.model.num_anchors, 2)


def _fixed_batch(cfg, shards_dir):
    """The first loader batch of ``shards_dir`` on the device and four hand-set anchors."""
    from s2e_jax.data.loader import make_loader

    loader = make_loader(dataclasses.replace(cfg.data, sources=(shards_dir,),
                                             context=cfg.model.context,
                                             horizon=cfg.model.horizon))
    anchors = jax.numpy.asarray(np.array([[4.0, 0.0], [3.0, 1.0], [3.0, -1.0], [1.0, 0.0]]))
    return parallel.device_batch(next(loader)), anchors


def test_loss_decreases_on_a_fixed_batch(shards_dir):
    cfg = dataclasses.replace(pretrain.presets()["tiny"], lr=3e-3, warmup=1, steps=60)
    batch, anchors = _fixed_batch(cfg, shards_dir)
    state = pretrain.init_state(cfg, anchors)
    step = jax.jit(lambda s, b, a: pretrain.train_step(cfg, s, b, a))
    first = None
    for _ in range(40):
        state, m = step(state, batch, anchors)
        first = float(m["loss/total"]) if first is None else first
    assert float(m["loss/total"]) < first - 1.0
    # a batch with a NaN target: the step is skipped (params and optimizer kept) and counted
    bad = dict(batch, waypoints=batch["waypoints"].at[0, 0, 0].set(np.nan))
    after, m = step(state, bad, anchors)
    assert int(m["train/skipped_steps"]) == 1 and int(m["train/bad_in_a_row"]) == 1
    for x, y in zip(jax.tree.leaves((state.params, state.opt_state.inner_state)),
                    jax.tree.leaves((after.params, after.opt_state.inner_state)), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    after, m = step(after, batch, anchors)                       # training goes on
    assert int(m["train/skipped_steps"]) == 1 and int(m["train/bad_in_a_row"]) == 0
    assert np.isfinite(float(m["loss/total"]))


def test_bad_config_rejected_before_compile(shards_dir, tmp_path):
    cfg = _cfg(shards_dir, tmp_path)
    bad = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, image_size=32,
                                                            cnn_widths=(8, 8)))
    with pytest.raises(ConfigError, match="model.image_size"):
        pretrain.run(bad)
    with pytest.raises(ConfigError, match="patch_grid"):
        pretrain.run(dataclasses.replace(cfg, model=dataclasses.replace(cfg.model,
                                                                       patch_grid=3)))
    # anchors of another count: refused naming the file and both counts, before compiling
    wrong = tmp_path / "anchors-3.npz"
    np.savez(wrong, end=np.ones((3, 2), np.float32), start=np.zeros((3, 2), np.float32),
             count=np.ones(3), space=np.array("shape"))
    with pytest.raises(ConfigError, match=rf"{wrong} holds 3 anchors but "
                                          rf"model.num_anchors={cfg.model.num_anchors}"):
        pretrain.run(dataclasses.replace(cfg, anchors=str(wrong)))


def test_sweep_anchors_table(shards_dir, tmp_path):
    from s2e_jax import sweep

    base = _cfg(shards_dir, tmp_path, steps=2, eval_every=2, checkpoint_every=2, log_every=1)
    rows = sweep.run(sweep.SweepConfig(out_dir=str(tmp_path / "sw"), counts=(1, 2), base=base))
    assert [r["anchors"] for r in rows] == [1, 2]
    assert rows[0]["mode_acc"] == 1.0 and rows[0]["p_max"] == pytest.approx(1.0)  # one mode
    (sweep_dir,) = (tmp_path / "sw").iterdir()
    assert "| 2 |" in (sweep_dir / "anchors.md").read_text()
    assert (sweep_dir / "anchors.png").stat().st_size > 1000


def test_sft_collects_with_the_policy_and_starts_from_it(shards_dir, tmp_path):
    """S2E-SFT: rollouts of an exported policy become shards; BC starts from its weights."""
    from s2e_jax.data import collect
    from s2e_jax.models.config import named

    cfg = _cfg(shards_dir, tmp_path / "bc", steps=2, checkpoint_every=2, eval_every=2)
    pretrain.run(cfg)
    (run,) = (tmp_path / "bc").iterdir()
    policy = export_run(ExportConfig(run=str(run), out=str(tmp_path / "bc.msgpack")))
    # the policy drives (its camera: 16x16, 2 past frames); collisions are dropped
    base = collect.presets()["tiny"]
    man = collect.run(dataclasses.replace(base, out=str(tmp_path / "sft"), policy=str(policy),
                                          steps=12, min_steps=2))
    assert man["num_trajectories"] + man["num_rejected"] == 2
    assert man["driver"] == str(policy)
    # init: the policy's model config (a different one is replaced) and anchors are used; with
    # lr = 0 the finetuned export equals the policy exactly
    sft = dataclasses.replace(cfg, out_dir=str(tmp_path / "ft"), init=str(policy), lr=0.0,
                              model=dataclasses.replace(named("tiny"), d_model=64))
    pretrain.run(sft)
    (run_ft,) = (tmp_path / "ft").iterdir()
    out = export_run(ExportConfig(run=str(run_ft), out=str(tmp_path / "ft.msgpack")))
    p0, a0, m0 = load_exported(policy)
    p1, a1, m1 = load_exported(out)
    assert m1 == m0
    np.testing.assert_array_equal(a0, a1)
    for x, y in zip(jax.tree.leaves(p0), jax.tree.leaves(p1), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_index_mode_step_matches_decoded_frames(shards_dir):
    """The frame table on the device gives the same batch and the same loss as decoding."""
    from s2e_jax.data.loader import make_loader

    cfg = pretrain.presets()["tiny"]
    lc = dataclasses.replace(cfg.data, sources=(shards_dir,), context=cfg.model.context,
                             horizon=cfg.model.horizon)
    dec = parallel.device_batch(next(make_loader(lc)))
    loader = make_loader(dataclasses.replace(lc, frames="index"))
    table = jax.numpy.asarray(loader.frame_table())
    idx = parallel.device_batch(next(loader), table=table)
    assert dec.keys() == idx.keys()
    for k in dec:
        np.testing.assert_array_equal(np.asarray(dec[k]), np.asarray(idx[k]), err_msg=k)
    with pytest.raises(ValueError, match="frame table"):
        parallel.device_batch(next(loader))


def test_schedule_by_hand():
    """Warmup to lr, cosine to 1% of lr at ``steps``: halfway, lr x (1 + 0.01) / 2."""
    cfg = dataclasses.replace(pretrain.PretrainConfig(), lr=2e-4, warmup=100, steps=1100)
    sched = pretrain.schedule(cfg)
    assert float(sched(50)) == pytest.approx(1e-4)
    assert float(sched(100)) == pytest.approx(2e-4)
    assert float(sched(600)) == pytest.approx(2e-4 * 1.01 / 2)
    assert float(sched(1100)) == pytest.approx(2e-6)


def test_time_box_stops_with_eval_and_checkpoint(shards_dir, tmp_path, capsys):
    """max_minutes ends the run after the step that passes it: logged (with wall clock and
    the window's samples/s), evaluated and checkpointed, so resume continues from there; the
    message says the cosine schedule did not anneal."""
    import json

    from s2e_jax.checkpoint import Checkpointer

    cfg = _cfg(shards_dir, tmp_path, steps=50, checkpoint_every=100, eval_every=100,
               log_every=10, max_minutes=1e-6, warmup=1)
    last = pretrain.run(cfg).metrics
    out = capsys.readouterr().out
    assert "at step 1 of 50" in out and "schedule stopped at lr = 1.00 x peak" in out
    (run,) = tmp_path.iterdir()
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 1] and "eval/map" in last
    assert rows[0]["wall_s"] > 0 and rows[0]["samples_per_s"] > 0
    # the first row says where the time before the loop went; the phases add up to it
    phases = ("loaders", "anchors", "init", "frame_table")
    r = rows[0]
    assert all(r[f"setup/{k}_s"] >= 0 for k in phases) and r["setup/first_step_s"] > 0
    assert sum(r[f"setup/{k}_s"] for k in phases) <= r["setup/before_first_step_s"] + 1e-6
    assert r["setup/before_first_step_s"] + r["setup/first_step_s"] == pytest.approx(
        r["wall_s"], abs=1e-3)
    # where the main thread spent the step: every phase timed, together within the step's
    # share of the wall clock (the first step: its compile is in the dispatch)
    host = [r[f"host/{k}_ms"] for k in pretrain.HOST_PHASES]
    assert all(h >= 0 for h in host) and host[2] > 0
    assert sum(host) <= 1e3 * r["setup/first_step_s"] + 1e-6
    with Checkpointer(run / "checkpoints", async_save=False) as ck:
        assert ck.latest_step() == 1


def test_loader_state_of_another_process_count_is_refused():
    """A checkpoint written by 2 processes keeps one loader state each; this 1-process run
    refuses it by name instead of reading another process's position."""
    saved = {"processes": [{"version": 1}, {"version": 1}]}
    with pytest.raises(ValueError, match="checkpoint step 7.*2 processes; this run has 1"):
        pretrain.own_loader_state(saved, 7)
    one = {"version": 1, "stream": {}}
    assert pretrain.own_loader_state(one, 7) is one
    assert pretrain.own_loader_state({"processes": [one]}, 7) is one


def test_every_eval_scores_the_same_samples(shards_dir):
    """Rewound to its start, the eval loader gives the same metrics for the same params at
    every eval; read on without the rewind, it scores other samples (the draw moved minADE
    as much as the gaps of the anchor sweep)."""
    from s2e_jax.data.loader import make_loader

    cfg = pretrain.presets()["tiny"]
    loader = make_loader(dataclasses.replace(cfg.data, sources=(shards_dir,), batch_size=4,
                                             threads=2, context=cfg.model.context,
                                             horizon=cfg.model.horizon, seed=1))
    anchors = jax.numpy.asarray(np.array([[4.0, 0.0], [3.0, 1.0], [3.0, -1.0], [1.0, 0.0]]))
    params = pretrain.init_state(cfg, anchors).params
    eval_fn = jax.jit(lambda p, b, a: pretrain.eval_step(cfg, p, b, a))
    start = loader.get_state()
    first = pretrain.evaluate(cfg, params, loader, anchors, eval_fn, 2, start=start)
    drawn_on = pretrain.evaluate(cfg, params, loader, anchors, eval_fn, 2)
    again = pretrain.evaluate(cfg, params, loader, anchors, eval_fn, 2, start=start)
    assert again == first
    assert drawn_on["eval/min_ade_m"] != first["eval/min_ade_m"]


def test_a_non_positive_cls_weight_is_refused_before_anything_runs(tmp_path):
    cfg = dataclasses.replace(pretrain.presets()["tiny"], cls_weight=0.0, out_dir=str(tmp_path))
    with pytest.raises(ConfigError, match="cls_weight"):
        pretrain.run(cfg)
    assert not list(tmp_path.iterdir())


def test_accumulated_microbatches_make_the_full_batch_step(shards_dir):
    """accum_steps=2 / 4: microbatches of every K-th sample, gradients averaged, one AdamW
    step: the loss, gradient norm and Adam moments of the plain step on the same batch (the
    loss is a mean over samples), to float rounding. (The moments, linear in the gradient,
    are compared: Adam's normalised update amplifies the rounding of near-zero entries.)"""
    cfg = dataclasses.replace(pretrain.presets()["tiny"], lr=3e-3, warmup=1)
    batch, anchors = _fixed_batch(cfg, shards_dir)
    state = pretrain.init_state(cfg, anchors)
    out = {}
    for k in (1, 2, 4):
        c = dataclasses.replace(cfg, accum_steps=k)
        out[k] = jax.jit(lambda s, b, a, c=c: pretrain.train_step(c, s, b, a))(state, batch,
                                                                               anchors)

    def moments(st):
        flat = jax.tree_util.tree_flatten_with_path(st.opt_state)[0]
        return {jax.tree_util.keystr(p): np.asarray(x) for p, x in flat
                if ".mu" in jax.tree_util.keystr(p) or ".nu" in jax.tree_util.keystr(p)}

    ref_s, ref_m = out[1]
    ref = moments(ref_s)
    assert len(ref) >= 2 * len(jax.tree.leaves(state.params))
    assert max(np.abs(v).max() for v in ref.values()) > 0     # the step saw gradients
    for k in (2, 4):
        s, m = out[k]
        for key in ("loss/total", "loss/nll", "loss/cls", "loss/reg", "train/grad_norm"):
            np.testing.assert_allclose(float(m[key]), float(ref_m[key]), rtol=1e-5,
                                       err_msg=f"{key}, accum_steps={k}")
        # tolerance against the largest moment of its kind: some leaves' true gradient is 0
        # (a key bias shifts every logit of a query alike), so theirs is rounding alone
        scale = {kind: max(np.abs(v).max() for n, v in ref.items() if kind in n)
                 for kind in (".mu", ".nu")}
        for name, v in moments(s).items():
            kind = ".mu" if ".mu" in name else ".nu"
            np.testing.assert_allclose(v, ref[name], rtol=1e-3, atol=1e-5 * scale[kind],
                                       err_msg=f"{name}, accum_steps={k}")
    bad = dataclasses.replace(_cfg(shards_dir, "/tmp/unused"), accum_steps=3)
    with pytest.raises(ConfigError, match="accum_steps=3"):
        pretrain.run(bad)
