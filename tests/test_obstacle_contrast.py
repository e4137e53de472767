"""experiments/obstacle_contrast.py: the contrast measures on hand cases, and one small run
end to end (the held-out obstacles stand out less than the narrow train styles')."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import obstacle_contrast as oc

pytestmark = pytest.mark.slow   # job-level: `make test-fast` skips this file


def test_contrast_by_hand():
    obstacle = np.array([[1.0, 0.0, 0.0], [0.5, 0.5, 0.5]])
    paving = np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5]])
    d, dl = oc.contrast(obstacle, paving)
    np.testing.assert_allclose(d, [1.0, 0.0])
    np.testing.assert_allclose(dl, [0.299, 0.0])
    # equal luma, different hue: a colour distance with no luma difference
    g = np.array([[0.0, 0.299 / 0.587, 0.0]])
    d, dl = oc.contrast(np.array([[1.0, 0.0, 0.0]]), g)
    assert d[0] > 1.0 and dl[0] == pytest.approx(0.0, abs=1e-12)


def test_small_run_end_to_end(tmp_path):
    assert oc.main([f"out_dir={tmp_path}", "scenes=12", f"out={tmp_path / 't.md'}"]) == 0
    (run,) = tmp_path.glob("obstacle-contrast-*")
    assert json.loads((run / "config.json").read_text())["scenes"] == 12
    text = (run / "contrast.md").read_text()
    assert (tmp_path / "t.md").read_text() == text
    rows = {r.split("|")[1].strip(): [float(x) for x in r.split("|")[2:-1]]
            for r in text.splitlines() if r.startswith("| ") and "styles" not in r}
    floored = "train, wide, obstacle_luma_min=0.1"        # the default last row
    assert set(rows) == {label for label, _, _ in oc.STYLES} | {floored}
    held, narrow = rows["held-out (the benchmark)"], rows["train, narrow"]
    assert min(held[0], narrow[0]) > 0                  # active obstacles in every set
    assert held[1] < narrow[1] and held[4] < narrow[4]  # colour and luma medians
    # the floor: the same obstacles, none left within 0.05 (nor 0.1) of its paving's luma
    wide = rows["train, wide"]
    assert rows[floored][0] == wide[0] and rows[floored][5] == 0.0 < wide[5]
    assert rows[floored][4] >= wide[4]
    d, dl = oc.contrast(*oc.pairs("train", "wide", 12, 0.1))
    assert dl.min() >= 0.1 - 1e-4
    # the held-out split ignores the floor
    for a, b in zip(oc.pairs("heldout", "narrow", 12), oc.pairs("heldout", "narrow", 12, 0.1),
                    strict=True):
        np.testing.assert_array_equal(a, b)
