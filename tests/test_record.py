"""Egocentric transforms, yaw wrap, validation and 5 Hz resampling (hypothesis properties)."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from s2e_jax.data.record import (
    Trajectory,
    from_robot_frame,
    resample,
    to_robot_frame,
    validate,
    wrap,
)

coord = st.floats(-1e3, 1e3, allow_nan=False)
angle = st.floats(-20.0, 20.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(coord, coord, angle, st.floats(0.01, 100.0))
def test_point_straight_ahead_is_plus_x(x, y, yaw, dist):
    origin = np.array([x, y])
    ahead = origin + dist * np.array([np.cos(yaw), np.sin(yaw)])
    local = to_robot_frame(ahead, origin, yaw)
    np.testing.assert_allclose(local, [dist, 0.0], atol=1e-6 * max(1.0, abs(x) + abs(y)))
    left = origin + dist * np.array([-np.sin(yaw), np.cos(yaw)])
    np.testing.assert_allclose(to_robot_frame(left, origin, yaw), [0.0, dist],
                               atol=1e-6 * max(1.0, abs(x) + abs(y)))


@settings(max_examples=200, deadline=None)
@given(coord, coord, angle, coord, coord)
def test_local_global_round_trip(x, y, yaw, px, py):
    origin, p = np.array([x, y]), np.array([px, py])
    back = from_robot_frame(to_robot_frame(p, origin, yaw), origin, yaw)
    np.testing.assert_allclose(back, p, atol=1e-9 * 1e3)
    # distances are preserved
    assert np.isclose(np.linalg.norm(to_robot_frame(p, origin, yaw)),
                      np.linalg.norm(p - origin), atol=1e-6)


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_yaw_wrap(a):
    w = wrap(a)
    assert -np.pi <= w < np.pi
    assert np.isclose(np.cos(w), np.cos(a), atol=1e-6) and np.isclose(np.sin(w), np.sin(a),
                                                                      atol=1e-6)


def _traj(n=9, rate=4.0):
    ts = np.arange(n) / rate
    return Trajectory(positions=np.stack([ts, 0 * ts], -1), yaw=np.zeros(n), timestamps=ts,
                      frames=np.zeros((n, 4, 4, 3), np.uint8), dataset="x", spacing=0.25)


def test_validate_reasons():
    t = _traj()
    assert validate(t) is None
    bad_t = t.timestamps.copy()
    bad_t[4] = bad_t[3]
    assert "strictly increasing" in validate(dataclasses.replace(t, timestamps=bad_t))
    nan = t.positions.copy()
    nan[2, 0] = np.nan
    assert "non-finite" in validate(dataclasses.replace(t, positions=nan))
    assert "yaw must be" in validate(dataclasses.replace(t, yaw=np.zeros(3)))
    assert "wrapped" in validate(dataclasses.replace(t, yaw=np.full(9, 4.0)))
    assert "uint8" in validate(dataclasses.replace(t, frames=t.frames.astype(np.float32)))


@settings(max_examples=50, deadline=None)
@given(st.integers(2, 60), st.sampled_from([2.0, 3.0, 4.0, 10.0, 15.0]),
       st.floats(0.0, 2e9))
def test_resample_frame_count(n, rate, t0):
    t = _traj(n, rate)
    t = dataclasses.replace(t, timestamps=t.timestamps + t0)
    r = resample(t)
    duration = (n - 1) / rate
    assert len(r) == int(np.floor(duration * 5 + 1e-6)) + 1     # samples at 0, 0.2, ... s
    np.testing.assert_allclose(np.diff(r.timestamps), 0.2, atol=1e-5)
    np.testing.assert_allclose(r.positions[:, 0], np.arange(len(r)) * 0.2, atol=1e-5)


# random trajectories: irregular gaps, duplicated and reversed timestamps, UTM-size coordinates
step = st.one_of(st.floats(0.01, 5.0), st.just(0.0), st.floats(-2.0, -1e-3))
offset = st.floats(-5e6, 5e6, allow_nan=False)


def _random_traj(steps, x0, y0, t0, seed):
    rng = np.random.default_rng(seed)
    n = len(steps) + 1
    ts = t0 + np.concatenate([[0.0], np.cumsum(steps)])
    pos = np.array([x0, y0]) + np.cumsum(rng.normal(0, 0.3, (n, 2)), 0)
    frames = (np.arange(n)[:, None, None, None] % 251 * np.ones((1, 2, 2, 3))).astype(np.uint8)
    return Trajectory(positions=pos, yaw=wrap(rng.uniform(-10, 10, n)), timestamps=ts,
                      frames=frames, dataset="x", spacing=0.25)


@settings(max_examples=200, deadline=None)
@given(st.lists(step, min_size=1, max_size=40), offset, offset, st.floats(0.0, 2e9),
       st.integers(0, 2**31))
def test_validator_flags_exactly_the_non_increasing_timestamps(steps, x0, y0, t0, seed):
    t = _random_traj(steps, x0, y0, t0, seed)
    reason = validate(t)
    bad = bool((np.diff(t.timestamps) <= 0).any())
    assert (reason is not None) == bad, (reason, steps)
    if bad:
        assert "strictly increasing" in reason


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(0.01, 5.0), min_size=1, max_size=40), offset, offset,
       st.floats(0.0, 2e9), st.integers(0, 2**31))
def test_resample_of_irregular_valid_trajectories(steps, x0, y0, t0, seed):
    """Any valid trajectory resamples at exactly 5 Hz from its first stamp, positions inside
    the source's bounding box, frames the source's nearest in time; valid again unless it is
    shorter than one 0.2 s step (then the writer rejects it as too short)."""
    t = _random_traj(steps, x0, y0, t0, seed)
    assert validate(t) is None
    r = resample(t)
    reason = validate(r)
    assert reason is None if t.duration >= 0.2 - 1e-6 else "too short" in reason
    rel = r.timestamps - t.timestamps[0]
    np.testing.assert_allclose(rel, np.arange(len(r)) * 0.2, atol=1e-6)
    assert rel[-1] <= t.timestamps[-1] - t.timestamps[0] + 1e-6
    lo, hi = t.positions.min(0), t.positions.max(0)
    scale = 1e-9 * max(1.0, abs(x0) + abs(y0))
    assert (r.positions >= lo - scale).all() and (r.positions <= hi + scale).all()
    src_rel = t.timestamps - t.timestamps[0]
    for k in range(len(r)):
        i = int(r.frames[k, 0, 0, 0])          # frame i carries its index (mod 251)
        d = np.abs(src_rel - rel[k])
        assert np.isclose(d[[j for j in range(len(t)) if j % 251 == i]].min(), d.min(),
                          atol=1e-6)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(0.05, 2.0), min_size=1, max_size=30), offset, offset,
       st.integers(0, 2**31))
def test_resample_commutes_with_a_translation(steps, x0, y0, seed):
    t = _random_traj(steps, 0.0, 0.0, 0.0, seed)
    moved = dataclasses.replace(t, positions=t.positions + [x0, y0])
    np.testing.assert_allclose(resample(moved).positions - [x0, y0], resample(t).positions,
                               atol=1e-8 * max(1.0, abs(x0) + abs(y0)))
