"""experiments/jitter_coverage.py: its descriptor and nearest distances on hand cases, and
one tiny run end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import jitter_coverage as jc

pytestmark = pytest.mark.slow   # job-level: `make test-fast` skips this file


def test_descriptor_is_the_grid_mean_colour():
    img = np.zeros((1, 4, 4, 3), np.uint8)
    img[0, :2, :2] = (255, 0, 0)          # top-left cell of a 2 x 2 grid: red
    img[0, 2:, 2:, 2] = 51                # bottom-right: blue 0.2
    d = jc.descriptor(img, grid=2).reshape(2, 2, 3)
    np.testing.assert_allclose(d[0, 0], [1, 0, 0])
    np.testing.assert_allclose(d[1, 1], [0, 0, 0.2])
    np.testing.assert_allclose(d[0, 1], 0)


def test_nearest_distances_by_hand():
    refs = np.array([[0.0, 0.0], [3.0, 4.0]])
    q = np.array([[0.0, 1.0], [3.0, 4.0], [6.0, 8.0]])
    np.testing.assert_allclose(jc.nearest(q, refs), [1.0, 0.0, 5.0], atol=1e-7)


def test_one_street_end_to_end(tmp_path):
    assert jc.main([f"out_dir={tmp_path}", "strengths=0,0.3", "scenes=1", "draws=1",
                    f"out={tmp_path / 'table.md'}"]) == 0
    (run,) = tmp_path.glob("jitter-coverage-*")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["strengths"] == [0.0, 0.3] and cfg["scenes"] == 1
    table = (run / "coverage.md").read_text()
    assert (tmp_path / "table.md").read_text() == table
    rows = [r for r in table.splitlines() if r.startswith("| 0")]
    assert len(rows) == 2 and "16 train-style reference frames" in table
    for r in rows:
        covered = float(r.strip("| ").split("|")[-1])
        assert 0.0 <= covered <= 1.0
