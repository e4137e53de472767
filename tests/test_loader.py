"""The training loader on tiny synthetic shards with hand-derived expectations.

Every frame is a solid colour 10 * i (i = its index within the trajectory), so a decoded frame
names its index (JPEG error is far below 5). Trajectories are at 5 Hz already (timestamps
0.2 * i), so conversion does not move a pose or a frame.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from s2e_jax.data import shards
from s2e_jax.data.loader import LoaderConfig, benchmark, make_loader
from s2e_jax.data.record import Trajectory

SPACING = 0.25
STEP = 0.2 / SPACING              # normalised step of 1 m/s at 5 Hz
R, N_ARC = 2.0, 21                # quarter circle of radius 2 m in 20 steps
DELTA = (np.pi / 2) / (N_ARC - 1)


def make_traj(pos, yaw, name, dataset, size=16) -> Trajectory:
    pos = np.asarray(pos, np.float64)
    n = len(pos)
    colour = ((10 * np.arange(n)) % 250).astype(np.uint8)
    frames = np.ascontiguousarray(
        np.broadcast_to(colour[:, None, None, None], (n, size, size, 3)))
    return Trajectory(positions=pos, yaw=np.broadcast_to(np.asarray(yaw, np.float64), (n,)).copy(),
                      timestamps=np.arange(n) * 0.2, frames=frames, dataset=dataset,
                      spacing=SPACING, name=name)


def line(n, name="line", dataset="line"):
    i = np.arange(n)
    return make_traj(np.stack([i * 0.2, np.zeros(n)], -1), 0.0, name, dataset)


def up(n, name="up", dataset="up"):
    i = np.arange(n)
    return make_traj(np.stack([np.full(n, 3.0), 1.0 + i * 0.2], -1), np.pi / 2, name, dataset)


def arc():
    th = np.arange(N_ARC) * DELTA
    return make_traj(np.stack([R * np.sin(th), R * (1 - np.cos(th))], -1), th, "arc", "arc")


def frame_ids(img: np.ndarray) -> np.ndarray:
    """Frame index of each solid-colour image ``[..., H, W, 3]``."""
    return np.rint(img.reshape(*img.shape[:-3], -1).mean(-1) / 10).astype(int)


def drawn_offset(seed, source, index, epoch, lo, hi):
    """The documented goal-offset draw (before clipping)."""
    return int(np.random.default_rng([seed, source, index, epoch]).integers(lo, hi + 1))


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("shards")
    paths = {}
    for name, trajs in {"line": [line(25)], "up": [up(22)], "arc": [arc()],
                        "many": [line(20, f"l{k}", f"ds{k % 2}") for k in range(6)],
                        "short": [line(8, "s1"), line(10, "s2")]}.items():
        shards.convert(trajs, root / name)
        paths[name] = str(root / name)
    return paths


def one_pass(src, n, **kw):
    """A loader whose first batch is one whole epoch of a source with ``n`` samples."""
    return make_loader(LoaderConfig(sources=(src,), batch_size=n, **kw))


def with_images(loader, b):
    """A batch with ``frames`` / ``goal_image`` (gathered from the frame table in the index
    mode)."""
    if "frames" in b:
        return b
    table = loader.frame_table()
    return {**b, "frames": table[b["frame_index"]], "goal_image": table[b["goal_index"]]}


FRAMES = pytest.mark.parametrize("frames", ["decode", "index"])


@FRAMES
def test_straight_line_geometry_goal_and_frames(data, frames):
    n, h, ctx = 25 - 10, 10, 10
    loader = one_pass(data["line"], n, horizon=h, context=ctx, goal_min=5, goal_max=40, seed=3,
                      frames=frames)
    assert loader.num_samples == (n,)
    b = with_images(loader, next(loader))
    t = b["sample_index"]
    assert sorted(t.tolist()) == list(range(n))           # one trajectory: index == t
    k = np.arange(1, h + 1)
    np.testing.assert_allclose(b["waypoints"][..., 0], np.broadcast_to(k * STEP, (n, h)),
                               atol=1e-5)
    np.testing.assert_allclose(b["waypoints"][..., 1], 0, atol=1e-6)
    np.testing.assert_allclose(b["velocity_scale"], 0.8, atol=1e-5)
    np.testing.assert_allclose(b["spacing"], SPACING)
    for j, tj in enumerate(t.tolist()):
        off = min(drawn_offset(3, 0, tj, 0, 5, 40), 24 - tj)    # clipped to the last frame
        assert b["goal_offset"][j] == off
        np.testing.assert_allclose(b["goal_point"][j], (off * STEP, 0), atol=1e-5)
        assert frame_ids(b["goal_image"][j]) == tj + off
        want = np.clip(np.arange(tj - ctx, tj + 1), 0, None)   # oldest first, pad with 0
        np.testing.assert_array_equal(frame_ids(b["frames"][j]), want)
    # Some goals are clipped and some are not with this seed, so both branches ran.
    drawn = np.array([drawn_offset(3, 0, tj, 0, 5, 40) for tj in t])
    assert (drawn > 24 - t).any() and (drawn <= 24 - t).any()
    assert b["frames"].dtype == np.uint8 and b["frames"].shape == (n, ctx + 1, 16, 16, 3)


@FRAMES
def test_padding_at_trajectory_start(data, frames):
    loader = one_pass(data["line"], 15, context=4, frames=frames)
    b = with_images(loader, next(loader))
    j = int(np.flatnonzero(b["sample_index"] == 2)[0])
    np.testing.assert_array_equal(frame_ids(b["frames"][j]), [0, 0, 0, 1, 2])
    j = int(np.flatnonzero(b["sample_index"] == 9)[0])
    np.testing.assert_array_equal(frame_ids(b["frames"][j]), [5, 6, 7, 8, 9])


@FRAMES
def test_heading_up_is_forward_in_robot_frame(data, frames):
    n = 22 - 10
    b = next(one_pass(data["up"], n, frames=frames))
    k = np.arange(1, 11)
    np.testing.assert_allclose(b["waypoints"], np.broadcast_to(
        np.stack([k * STEP, 0 * k], -1), (n, 10, 2)), atol=1e-5)
    np.testing.assert_allclose(b["goal_point"][:, 1], 0, atol=1e-5)
    np.testing.assert_allclose(b["goal_point"][:, 0], b["goal_offset"] * STEP, atol=1e-5)


@FRAMES
def test_quarter_circle_turn(data, frames):
    # On a circle the next points in the robot frame are the same at every t:
    # (R sin(k d), R (1 - cos(k d))), a left turn (+y); each step is the chord 2 R sin(d / 2).
    n, h = N_ARC - 5, 5
    b = next(one_pass(data["arc"], n, horizon=h, frames=frames))
    k = np.arange(1, h + 1) * DELTA
    want = np.stack([R * np.sin(k), R * (1 - np.cos(k))], -1) / SPACING
    np.testing.assert_allclose(b["waypoints"], np.broadcast_to(want, (n, h, 2)), atol=2e-4)
    np.testing.assert_allclose(b["velocity_scale"], 2 * R * np.sin(DELTA / 2) / SPACING,
                               atol=2e-4)
    off = b["goal_offset"] * DELTA
    np.testing.assert_allclose(b["goal_point"],
                               np.stack([R * np.sin(off), R * (1 - np.cos(off))], -1) / SPACING,
                               atol=2e-4)


def first(loader, n):
    return [next(loader) for _ in range(n)]


def same(a, b):
    return all(x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x)
               for x, y in zip(a, b, strict=True))


def test_determinism_and_seed(data):
    cfg = LoaderConfig(sources=(data["many"],), batch_size=16, seed=1)
    a, b = first(make_loader(cfg), 3), first(make_loader(cfg), 3)
    assert same(a, b)
    c = first(make_loader(LoaderConfig(sources=(data["many"],), batch_size=16, seed=2)), 3)
    assert not all(np.array_equal(x["sample_index"], y["sample_index"])
                   for x, y in zip(a, c, strict=True))


def test_epochs_reshuffle_and_cover(data):
    n = 6 * 10
    loader = make_loader(LoaderConfig(sources=(data["many"],), batch_size=n, epochs=2,
                                      drop_remainder=False))
    e0, e1 = next(loader), next(loader)
    for e in (e0, e1):
        assert sorted(e["sample_index"].tolist()) == list(range(n))
    assert not np.array_equal(e0["sample_index"], e1["sample_index"])
    with pytest.raises(StopIteration):
        next(loader)


# one worker case: both modes run the same batch pipeline, and decode's (its frame-reading
# thread pool pickled for the workers) is the larger
@pytest.mark.parametrize("workers,frames", [(0, "decode"), (2, "decode"), (0, "index")])
def test_resume_is_exact(data, workers, frames):
    cfg = LoaderConfig(sources=(data["many"], data["line"]), weights=(0.7, 0.3),
                       batch_size=8, seed=5, workers=workers, frames=frames)
    loader = make_loader(cfg)
    first(loader, 3)
    state = json.loads(json.dumps(loader.get_state()))
    after = first(loader, 2)
    loader.close()
    resumed = make_loader(cfg)
    resumed.set_state(state)
    assert same(after, first(resumed, 2))
    resumed.close()
    other = make_loader(LoaderConfig(sources=cfg.sources, weights=cfg.weights, batch_size=8,
                                     seed=6, workers=workers, frames=frames))
    with pytest.raises(ValueError, match="seed"):
        other.set_state(state)


def test_mixing_weights_and_dataset_ids(data):
    loader = make_loader(LoaderConfig(sources=(data["line"], data["up"]), weights=(0.8, 0.2),
                                      batch_size=50))
    assert loader.dataset_names == ("line", "up")
    ids = np.concatenate([b["dataset_id"] for b in first(loader, 8)])
    assert abs(np.mean(ids == 0) - 0.8) < 0.05
    # Default weights: proportional to the sample counts (15 and 12).
    loader = make_loader(LoaderConfig(sources=(data["line"], data["up"]), batch_size=27))
    b = np.concatenate([b["source_id"] for b in first(loader, 4)])
    assert abs(np.mean(b == 0) - 15 / 27) < 0.05


def test_dataset_ids_are_global_across_sources(data):
    loader = make_loader(LoaderConfig(sources=(data["line"], data["many"]), batch_size=32))
    assert loader.dataset_names == ("line", "ds0", "ds1")
    b = next(loader)
    assert set(b["dataset_id"][b["source_id"] == 0].tolist()) == {0}
    assert set(b["dataset_id"][b["source_id"] == 1].tolist()) <= {1, 2}


def test_process_shards_are_disjoint_and_cover(data):
    seen = []
    for p in range(2):
        loader = make_loader(LoaderConfig(sources=(data["many"],), batch_size=14, epochs=1,
                                          drop_remainder=False), process_index=p, process_count=2)
        assert loader.local_batch_size == 7
        seen.append(np.concatenate([b["sample_index"] for b in loader]).tolist())
        assert len(seen[-1]) == len(set(seen[-1])) == 30
    assert not set(seen[0]) & set(seen[1])
    assert sorted(seen[0] + seen[1]) == list(range(60))


def test_process_defaults_come_from_jax(data, monkeypatch):
    import jax

    monkeypatch.setattr(jax, "process_index", lambda: 1)
    monkeypatch.setattr(jax, "process_count", lambda: 3)
    loader = make_loader(LoaderConfig(sources=(data["many"],), batch_size=6))
    assert (loader.process_index, loader.process_count, loader.local_batch_size) == (1, 3, 2)
    assert all(i % 3 == 1 for b in first(loader, 5) for i in b["sample_index"].tolist())


def test_element_spec_matches_batches(data):
    loader = make_loader(LoaderConfig(sources=(data["line"],), batch_size=4, context=3,
                                      horizon=6))
    b = next(loader)
    spec = loader.element_spec()
    assert spec.keys() == b.keys()
    for k, (shape, dtype) in spec.items():
        assert (b[k].shape, b[k].dtype) == (shape, dtype), k


def test_errors_name_the_problem(data, tmp_path):
    with pytest.raises(shards.ShardError, match="nowhere"):
        make_loader(LoaderConfig(sources=(str(tmp_path / "nowhere"),)))
    with pytest.raises(ValueError, match="weights"):
        make_loader(LoaderConfig(sources=(data["line"], data["up"]), weights=(1.0,)))
    with pytest.raises(ValueError, match="short"):
        make_loader(LoaderConfig(sources=(data["line"], data["short"]), horizon=10))
    with pytest.raises(ValueError, match="sources"):
        make_loader(LoaderConfig())
    with pytest.raises(ValueError, match="batch_size"):
        make_loader(LoaderConfig(sources=(data["line"],), batch_size=5), process_index=0,
                    process_count=2)


def test_benchmark_reports_throughput(data):
    r = benchmark(LoaderConfig(sources=(data["many"],), batch_size=8), batches=2)
    assert r["samples_per_s"] > 0 and r["batch_size"] == 8 and r["batches"] == 2
    assert r["warmup_batches"] == 1          # no worker processes: the first batch only


def test_index_mode_gathers_the_same_frames(data):
    """frames="index": row indices into the frame table give exactly the decoded frames."""
    srcs = (data["line"], data["many"], data["up"])
    dec = make_loader(LoaderConfig(sources=srcs, batch_size=16, seed=3))
    idx = make_loader(LoaderConfig(sources=srcs, batch_size=16, seed=3, frames="index"))
    table = idx.frame_table()
    assert table.shape == (25 + 6 * 20 + 22, 16, 16, 3)
    for _ in range(3):
        a, b = next(dec), next(idx)
        assert "frames" not in b and b["frame_index"].dtype == np.int32
        np.testing.assert_array_equal(table[b["frame_index"]], a["frames"])
        np.testing.assert_array_equal(table[b["goal_index"]], a["goal_image"])
        for k in ("waypoints", "goal_point", "sample_index", "source_id"):
            np.testing.assert_array_equal(a[k], b[k])
    spec = idx.element_spec()
    assert spec.keys() == b.keys()
    for k, (shape, dtype) in spec.items():
        assert (b[k].shape, b[k].dtype) == (shape, dtype), k


@pytest.mark.parametrize("workers,epochs,drop", [(0, 0, True), (2, 1, False)])
def test_batches_are_grains_own_batching(data, workers, epochs, drop):
    """The loader batches before it iterates (its docstring); its batches hold the samples
    that grain's own per-sample batching of the same stream gives, in order: with workers
    (each batching its slice) and at the end of a finite stream (partial last batches)."""
    import grain

    srcs = (data["many"], data["line"], data["up"])
    cfg = LoaderConfig(sources=srcs, batch_size=7, seed=4, workers=workers, epochs=epochs,
                       drop_remainder=drop, threads=2, frames="index")
    n = 6 if epochs == 0 else 10**6
    with make_loader(cfg) as loader:
        ref = loader.keys.to_iter_dataset().batch(7, drop_remainder=drop)
        if workers:
            ref = ref.mp_prefetch(grain.MultiprocessingOptions(num_workers=workers))
        want, got = list(itertools.islice(ref, n)), list(itertools.islice(loader, n))
    assert len(got) == len(want) and (epochs == 0 or len(got[-1]["sample_index"]) < 7)
    for (source, index, _), b in zip(want, got, strict=True):
        np.testing.assert_array_equal(b["source_id"], source)
        np.testing.assert_array_equal(b["sample_index"], index)


def test_a_version_1_state_resumes(data):
    """Before 2026-12-24 the loader's grain state counted samples (``next_index`` 24 after
    three batches of 8); such a state resumes at the same batch."""
    cfg = LoaderConfig(sources=(data["many"],), batch_size=8, seed=2, frames="index")
    with make_loader(cfg) as loader:
        first(loader, 3)
        state = loader.get_state()
        want = first(loader, 2)
    assert state["version"] == 2 and state["grain"] == {"next_index": 3}
    old = {**state, "version": 1, "grain": {"next_index": 24}}
    with make_loader(cfg) as resumed:
        resumed.set_state(old)
        assert same(want, first(resumed, 2))
    with make_loader(cfg) as other, pytest.raises(ValueError, match="v1 or v2"):
        other.set_state({**state, "version": 7})
