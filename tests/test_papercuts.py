"""Small things a new user meets: the note about clamped sections, the labelled eval strip."""

from __future__ import annotations

import numpy as np

from autoint_cli.cli.render import NEGATIVE_QUIET, negative_note
from autoint_cli.evaluation.outputs import ERROR_SCALE, colormap_table
from autoint_cli.evaluation.strips import MIN_HEIGHT, labelled_strip, layout


def stats(negative: int) -> dict:
    return {"views": 2, "width": 10, "height": 5, "n_sections": 8, "negative_sections": negative}


def test_negative_note_is_quiet_below_the_threshold_and_explains_above():
    total = 2 * 10 * 5 * 8
    assert negative_note(stats(0)) is None
    assert negative_note(stats(0) | {"n_sections": None}) is None  # NeRF: no sections
    assert negative_note(stats(int(NEGATIVE_QUIET * total) - 1)) is None
    note = negative_note(stats(552))  # 69 %, as a 3-minute lego run
    assert note.startswith("note: 69% of the sections had ΔΦσ < 0, rendered as 0: usual")
    assert "--consistency" in note and "docs/beyond-the-paper.md" in note
    assert "\n" not in note


def test_strip_is_labelled_enlarged_and_has_the_scale():
    rng = np.random.default_rng(0)
    gt, pred, heat = (rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(3))
    strip = labelled_strip(gt, pred, heat, 23.456, ERROR_SCALE, colormap_table())
    lay = layout(48, 64)
    assert lay.scale == 6 and 48 * lay.scale >= MIN_HEIGHT and strip.shape == (*lay.size, 3)
    for (top, left), img in zip(lay.panels, (gt, pred, heat), strict=True):
        np.testing.assert_array_equal(
            strip[top : top + 288, left : left + 384], img.repeat(6, 0).repeat(6, 1)
        )
    top, left = lay.bar
    bar = strip[top : top + 288, left + 7]  # the scale: largest error at the top
    np.testing.assert_array_equal(bar[0], colormap_table()[-1])
    np.testing.assert_array_equal(bar[-1], colormap_table()[0])
    titles = strip[: lay.panels[0][0]]
    assert (titles < 100).any(axis=-1).sum() > 200  # text drawn above each panel
    assert layout(400, 400).scale == 1  # large views stay as they are
    # a different PSNR draws a different title
    assert (labelled_strip(gt, pred, heat, 9.0, ERROR_SCALE, colormap_table()) != strip).any()
