"""Area downscaling (data.factor) in numpy: block means, bit-identical to OpenImageIO's box
resize (what earlier versions used) at the power-of-two factors datasets use; no OpenImageIO."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from autoint_cli.data.images import check_factor, downscale, prepare
from autoint_cli.errors import UserError


def oiio_box(img: np.ndarray, factor: int) -> np.ndarray:
    """OpenImageIO's box-filter resize to [H/factor, W/factor, C] (the earlier implementation)."""
    oiio = pytest.importorskip("OpenImageIO")
    h, w, c = img.shape
    roi = oiio.ROI(0, w // factor, 0, h // factor, 0, 1, 0, c)
    out = oiio.ImageBufAlgo.resize(oiio.ImageBuf(np.ascontiguousarray(img)), "box", roi=roi)
    assert not out.has_error, out.geterror()
    return out.get_pixels(oiio.FLOAT).reshape(h // factor, w // factor, c)


@pytest.mark.parametrize("factor", [2, 4, 8])
@pytest.mark.parametrize("channels", [1, 3, 4])
def test_bit_identical_to_openimageio_at_power_of_two_factors(factor, channels):
    rng = np.random.default_rng(factor * 10 + channels)
    img = rng.random((24 * factor, 40 * factor, channels), dtype=np.float32)
    ours = downscale(img, factor)
    assert ours.dtype == np.float32 and ours.shape == (24, 40, channels)
    assert np.array_equal(ours, oiio_box(img, factor))


@pytest.mark.parametrize("factor", [3, 5])
def test_other_factors_within_a_rounding_of_openimageio(factor):
    rng = np.random.default_rng(factor)
    img = rng.random((12 * factor, 20 * factor, 3), dtype=np.float32)
    ours, theirs = downscale(img, factor), oiio_box(img, factor)
    exact = img.astype(np.float64).reshape(12, factor, 20, factor, 3).mean(axis=(1, 3))
    # both are float32 roundings of the exact mean (OpenImageIO's weights 1/f² are rounded too)
    assert np.abs(ours - exact).max() < 3e-7 and np.abs(theirs - exact).max() < 3e-7
    assert np.abs(ours - theirs).max() < 5e-7


def test_each_pixel_is_its_block_mean():
    img = np.arange(4 * 6 * 2, dtype=np.float32).reshape(4, 6, 2)
    out = downscale(img, 2)
    assert out.shape == (2, 3, 2)
    assert out[0, 0].tolist() == [(0 + 2 + 12 + 14) / 4, (1 + 3 + 13 + 15) / 4]
    assert out[1, 2].tolist() == img[2:4, 4:6].mean(axis=(0, 1)).tolist()
    assert downscale(img, 1) is img


def test_sizes_the_factor_does_not_divide_are_refused():
    # as before: a factor must divide both sides (no silent crop or partial-block average)
    with pytest.raises(UserError, match=r"x\.png: downscale factor 4 does not divide the image "
                       r"size 10x8 \(W x H\)"):  # fmt: skip
        check_factor("x.png", (8, 10), 4)
    assert check_factor("x.png", (8, 12), 4) == (2, 3)
    with pytest.raises(ValueError, match="does not divide"):
        downscale(np.zeros((8, 10, 3), np.float32), 4)


def test_rgba_downscale_averages_premultiplied_colour():
    img = np.zeros((2, 2, 4), np.float32)
    img[0, 0] = [1.0, 0.0, 0.0, 1.0]  # one opaque red pixel, three transparent "green" ones
    img[..., 1] = np.where(img[..., 3] == 0, 1.0, 0.0)
    white = prepare(img, 2, 1.0)  # composited over white first
    assert np.allclose(white, [[[1.0, 0.75, 0.75]]])
    straight = prepare(img, 2, None)  # transparent colour does not bleed in
    assert np.allclose(straight, [[[1.0, 0.0, 0.0, 0.25]]])


def test_downscale_needs_no_openimageio():
    code = (
        "import sys; sys.modules['OpenImageIO'] = None\n"
        "import numpy as np\n"
        "from autoint_cli.data.images import downscale\n"
        "print(downscale(np.ones((8, 8, 3), np.float32), 4).tolist())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str([[[1.0] * 3] * 2] * 2)
