"""Everyday use: progress lines off a terminal, eval outputs named by image with mean ± std and
per-view images, float renders only on request, and logs that carry validation."""

import csv
import io
import json
from pathlib import Path
from types import SimpleNamespace

import imageio.v3 as iio
import numpy as np
import pytest
from rich.console import Console

from autoint_cli.cli.main import main
from autoint_cli.evaluation import read_metrics_json
from autoint_cli.evaluation.outputs import ERROR_SCALE, colormap_table, error_map, save_view_images
from autoint_cli.evaluation.strips import layout
from autoint_cli.metrics import psnr
from autoint_cli.progress import Progress
from autoint_cli.training.logs import TrainLog, read_log

from .test_training import TINY


def sets(*items):
    return [x for item in items for x in ("--set", item)]


@pytest.fixture(scope="module")
def trained(written, tmp_path_factory):
    """A 4-step run logged every step and validated every 2 steps."""
    run = tmp_path_factory.mktemp("everyday") / "run"
    extra = ["train.steps=4", "train.log_every=1", "train.val_every=2", "data.val_views=1"]
    args = sets(f"data.path={written['root'] / 'blender'}", *TINY, *extra)
    assert main(["train", "--run-dir", str(run), *args]) == 0
    return run


def invert_heat(rgb: np.ndarray) -> np.ndarray:
    """The error values [H, W] a heat map [H, W, 3] uint8 was drawn from (nearest colour)."""
    table = colormap_table().astype(np.int64)
    d = ((rgb[..., None, :].astype(np.int64) - table) ** 2).sum(-1)
    return d.argmin(-1) / 255 * ERROR_SCALE


# -- progress -------------------------------------------------------------------------------------


def test_progress_off_a_terminal_prints_a_line_per_tenth_and_a_last_one():
    buf = io.StringIO()
    console = Console(file=buf, width=200, force_terminal=False)
    with Progress("render test", 20, "views", console) as bar:
        for i in range(20):
            bar.advance(info=f"view {i}")
    lines = buf.getvalue().splitlines()
    assert len(lines) == 10  # every 2 views (a tenth of 20), the last one included
    assert lines[0].startswith("render test: 2/20 views (10 %), ")
    assert "views/s" in lines[0] and "ETA" in lines[0] and lines[0].endswith("— view 1")
    assert lines[-1].startswith("render test: 20/20 views (100 %)") and "done in" in lines[-1]


def test_progress_prints_on_time_too():
    buf = io.StringIO()
    bar = Progress("eval", 1000, "views", Console(file=buf, width=200), every_seconds=0.0)
    bar.advance()
    bar.advance()
    bar.close()
    assert [line.split(",")[0] for line in buf.getvalue().splitlines()] == [
        "eval: 1/1000 views (0 %)",
        "eval: 2/1000 views (0 %)",
    ]


# -- render ---------------------------------------------------------------------------------------


def test_render_prints_progress_and_writes_floats_only_when_asked(trained, tmp_path, capsys):
    plain = tmp_path / "plain"
    assert main(["render", str(trained), "--out", str(plain)]) == 0
    err = capsys.readouterr().err
    assert "render test: 1/2 views (50 %)" in err and "render test: 2/2 views (100 %)" in err
    assert sorted(p.name for p in plain.glob("rgb_*")) == ["rgb_000.png", "rgb_001.png"]
    assert json.loads((plain / "stats.json").read_text())["float_colours"] is False

    floats = tmp_path / "floats"
    assert main(["render", str(trained), "--out", str(floats), "--save-float"]) == 0
    rgb = np.load(floats / "rgb_001.npy", allow_pickle=False)
    assert rgb.shape == (32, 32, 3) and rgb.dtype == np.float32
    # the PNG is the float colours rounded to 8 bits
    np.testing.assert_array_equal(iio.imread(plain / "rgb_001.png")[..., :3], np.rint(rgb * 255))


# -- eval -----------------------------------------------------------------------------------------


def test_eval_names_views_by_image_with_std_and_images(trained, tmp_path, capsys):
    out = tmp_path / "eval"
    args = ["eval", str(trained), "--lpips", "none", "--out", str(out), "--save-images"]
    assert main([*args, "--no-reuse"]) == 0
    err = capsys.readouterr().err
    assert "eval: 2/2 views (100 %)" in err

    views, scenes, _ = read_metrics_json(out / "metrics.json")
    assert [v.view for v in views] == ["r_0", "r_1"]  # the test images' names
    rows = list(csv.DictReader((out / "views.csv").open()))
    assert [r["view"] for r in rows] == ["r_0", "r_1"]
    values = [v.psnr for v in views]
    assert scenes[0].psnr_std == pytest.approx(float(np.std(values)), abs=1e-12)
    assert scenes[0].psnr_std > 0 and scenes[0].ssim_std is not None
    assert scenes[0].lpips_std is None  # LPIPS not computed
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["scenes"][0]["psnr_std"] == pytest.approx(scenes[0].psnr_std)
    table = (out / "tables.md").read_text()
    assert f"{scenes[0].psnr:.2f} ± {scenes[0].psnr_std:.2f}" in table
    assert r"$\pm$" in (out / "tables.tex").read_text()
    scene_rows = list(csv.DictReader((out / "scenes.csv").open()))
    assert float(scene_rows[0]["psnr_std"]) == pytest.approx(scenes[0].psnr_std)

    folder = out / "images" / trained.name / "test"
    for name, score in zip(("r_0", "r_1"), views, strict=True):
        gt = iio.imread(folder / f"{name}_gt.png")
        pred = iio.imread(folder / f"{name}_pred.png")
        heat = iio.imread(folder / f"{name}_error.png")
        strip = iio.imread(folder / f"{name}_strip.png")
        assert gt.shape == pred.shape == heat.shape == (32, 32, 3)
        lay = layout(32, 32)  # enlarged ×8 (nearest), labelled, with a colour scale
        assert strip.shape == (*lay.size, 3) and lay.scale == 8
        for (top, left), img in zip(lay.panels, (gt, pred, heat), strict=True):
            panel = strip[top : top + 256, left : left + 256]
            np.testing.assert_array_equal(panel, img.repeat(8, 0).repeat(8, 1))
        assert (strip[: lay.panels[0][0]] < 128).any()  # the titles' ink
        # the heat map shows |gt − pred| (from the floats; the PNGs are those rounded)
        diff = np.abs(gt.astype(np.float64) - pred).mean(-1) / 255
        shown = invert_heat(heat)
        assert np.abs(shown - np.minimum(diff, ERROR_SCALE)).max() < 1.5 / 255 + ERROR_SCALE / 255
        assert psnr(pred / 255, gt / 255) == pytest.approx(score.psnr, abs=0.1)
    # no float colours without --save-float
    assert not list(trained.rglob("*.npy")) and not list(out.rglob("*.npy"))


def test_eval_reuses_only_a_render_with_float_colours_and_exactly(trained, tmp_path):
    folder = trained / "renders" / "test"
    assert main(["render", str(trained)]) == 0  # 8-bit only: not reusable
    before = (folder / "stats.json").read_text()
    assert main(["eval", str(trained), "--lpips", "none", "--out", str(tmp_path / "a")]) == 0
    assert (folder / "stats.json").read_text() != before  # rendered again (new timings)

    assert main(["eval", str(trained), "--lpips", "none", "--out", str(tmp_path / "b"),
                 "--save-float"]) == 0  # fmt: skip
    assert len(list(folder.glob("rgb_*.npy"))) == 2
    kept = (folder / "stats.json").read_text()
    assert main(["eval", str(trained), "--lpips", "none", "--out", str(tmp_path / "c")]) == 0
    assert (folder / "stats.json").read_text() == kept  # reused, not rendered
    fresh, reused = (read_metrics_json(tmp_path / x / "metrics.json")[0] for x in ("a", "c"))
    assert [v.psnr for v in reused] == [v.psnr for v in fresh]  # bit for bit
    assert [v.ssim for v in reused] == [v.ssim for v in fresh]

    assert main(["render", str(trained)]) == 0  # a render without floats drops the stale ones
    assert not list(folder.glob("rgb_*.npy"))


def test_error_heat_map_of_a_known_difference(tmp_path):
    gt = np.full((4, 8, 3), 0.5, np.float32)
    pred = gt.copy()
    ramp = np.linspace(0.0, 0.4, 8, dtype=np.float32)  # past the scale at the right end
    pred[..., 0] += 3 * ramp  # one channel off by 3·ramp: mean over channels = ramp
    pred[1, :, :] = gt[1] - ramp[:, None]  # all channels off by -ramp: mean = ramp
    np.testing.assert_allclose(error_map(pred, gt)[2], np.minimum(3 * ramp, 0.5) / 3, atol=1e-6)
    paths = save_view_images(tmp_path, "r_7", pred, gt)
    assert [p.name for p in paths.values()] == [
        "r_7_gt.png",
        "r_7_pred.png",
        "r_7_error.png",
        "r_7_strip.png",
    ]
    shown = invert_heat(iio.imread(paths["error"]))
    expected = np.minimum(error_map(pred, gt), ERROR_SCALE)
    assert np.abs(shown - expected).max() <= 0.5 * ERROR_SCALE / 255 + 1e-9
    assert shown[1, 0] == 0 and shown[1, -1] == ERROR_SCALE  # none, and saturated at 0.4
    lut = colormap_table()
    assert tuple(iio.imread(paths["error"])[0, 0]) == tuple(lut[0])  # black-ish: no error


# -- logs -----------------------------------------------------------------------------------------


def test_log_csv_has_val_psnr_on_validation_rows(trained):
    rows = read_log(trained / "log.csv")
    assert [r["step"] for r in rows] == [1, 2, 3, 4]
    assert [r["val_psnr"] is None for r in rows] == [True, False, True, False]
    assert all(5 < r["val_psnr"] < 60 for r in rows if r["val_psnr"] is not None)
    with open(trained / "log.csv", newline="") as f:
        raw = list(csv.DictReader(f))
    assert raw[0]["val_psnr"] == "" and float(raw[1]["val_psnr"]) == rows[1]["val_psnr"]
    assert (trained / "loss.png").stat().st_size > 0


def test_validation_off_a_logged_step_gets_its_own_row_and_resume_keeps_it(tmp_path):
    def step(k):
        return SimpleNamespace(step=k, loss=0.1 / k, psnr=10.0 + k, rays_per_second=1e3, lr=1e-3)

    log = TrainLog(tmp_path)
    log.step(step(1), 1.0)
    log.validation({"step": 1, "val_psnr": 20.5})
    log.validation({"step": 2, "val_psnr": 21.5})  # step 2 was not logged
    log.step(step(3), 3.0)
    log.close()
    rows = read_log(tmp_path / "log.csv")
    assert [(r["step"], r["loss"], r["val_psnr"]) for r in rows] == [
        (1, 0.1, 20.5),
        (2, None, 21.5),
        (3, 0.1 / 3, None),
    ]
    TrainLog(tmp_path, resume_step=2).close()  # resuming from step 2 keeps rows 1 and 2
    assert [(r["step"], r["val_psnr"]) for r in read_log(tmp_path / "log.csv")] == [
        (1, 20.5),
        (2, 21.5),
    ]


def test_a_logger_that_is_not_installed_is_one_line_exit_2(written, tmp_path, capsys):
    import importlib.util

    if importlib.util.find_spec("wandb") is not None:
        pytest.skip("wandb is installed")
    run = tmp_path / "run"
    args = sets(f"data.path={written['root'] / 'blender'}", *TINY, "train.logger=wandb")
    assert main(["train", "--run-dir", str(run), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["autoint: error: train.logger: wandb is not installed (pip install wandb)"]
    assert not Path(run).exists()  # nothing written
    capsys.readouterr()
    assert main(["train", "--run-dir", str(run), *sets("train.logger=slack")]) == 2
    assert "train.logger" in capsys.readouterr().err


def test_tensorboard_gets_validation_psnr_and_images(written, tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "run"
    extra = ["train.steps=2", "train.val_every=1", "data.val_views=1", "train.logger=tensorboard"]
    args = sets(f"data.path={written['root'] / 'blender'}", *TINY, *extra)
    assert main(["train", "--run-dir", str(run), *args]) == 0
    events = EventAccumulator(str(run / "tensorboard"), size_guidance={"images": 0})
    events.Reload()
    assert [e.step for e in events.Scalars("val/psnr")] == [1, 2]
    images = events.Images("val/images")
    assert images and (images[-1].width, images[-1].height) == (64, 32)
