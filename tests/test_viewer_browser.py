"""`autoint view` in a real browser: headless Chromium drives the page that viser serves.

The test trains a tiny run, starts ``autoint view`` on 127.0.0.1, waits for the first frame,
checks that the page shows the server's render (against the same frame rendered here), moves
the camera and sees a new frame, and drags the N slider and sees the frame time change.
Needs Debian's ``chromium`` and ``chromium-driver`` and the ``selenium`` and ``viser``
packages (``.ci/run`` installs them).
"""

from __future__ import annotations

import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from autoint_cli.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
CHROME_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--window-size=800,800",  # a square canvas: a square frame fills it however it is fitted
]  # fmt: skip

pytest.importorskip("viser", reason="the viewer extra is not installed (pip install viser)")
webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed")
if not (CHROMIUM and DRIVER):
    pytest.skip("no chromium/chromedriver (apt-get install chromium chromium-driver)", True)

from selenium.webdriver.common.action_chains import ActionChains  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.common.keys import Keys  # noqa: E402

STATS = re.compile(r"frame (\d+) · ([\d.]+) ms · (\d+)×(\d+) · N = (\d+)")


@pytest.fixture(scope="module")
def tiny_run(written, tmp_path_factory):
    """A run trained for a few steps on the built-in Blender scene (32 px)."""
    folder = tmp_path_factory.mktemp("view") / "run"
    items = [
        f"data.path={written['root'] / 'blender'}", "data.factor=1", "train.steps=120",
        "train.max_minutes=0", "train.threads=1", "field.width=32", "field.layers=2",
        "field.n_sections=8", "train.val_every=0", "train.log_every=60",
        "train.fused_kernels=false",
    ]  # fmt: skip
    overrides = [x for item in items for x in ("--set", item)]
    assert main(["train", "blender/cpu", "--run-dir", str(folder), *overrides]) == 0
    return folder


def start_viewer(run: Path) -> tuple[subprocess.Popen, str]:
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    env["OMP_NUM_THREADS"] = "1"
    proc = subprocess.Popen(
        [sys.executable, "-m", "autoint_cli", "view", str(run), "--host", "127.0.0.1",
         "--port", "0"],
        stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env,
    )  # fmt: skip
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stderr], daemon=True).start()
    deadline = time.time() + 120
    while time.time() < deadline:
        try:
            line = lines.get(timeout=1)
        except queue.Empty:
            if proc.poll() is not None:
                raise AssertionError(f"autoint view exited {proc.returncode}") from None
            continue
        found = re.search(r"(http://127\.0\.0\.1:\d+)", line)
        if found:
            return proc, found.group(1)
    proc.kill()
    raise AssertionError("autoint view printed no URL in 120 s")


@pytest.fixture
def browser(tmp_path):
    options = webdriver.ChromeOptions()
    for flag in CHROME_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={tmp_path / 'chromium-profile'}")
    options.binary_location = CHROMIUM
    driver = webdriver.Chrome(service=webdriver.ChromeService(DRIVER), options=options)
    yield driver
    driver.quit()


def stats(driver) -> tuple[int, float, int, int, int] | None:
    """(frame count, frame ms, width, height, N) from the page's stats panel."""
    found = STATS.search(driver.find_element(By.TAG_NAME, "body").text)
    if found is None:
        return None
    count, ms, w, h, n = found.groups()
    return int(count), float(ms), int(w), int(h), int(n)


def nominal(driver) -> int:
    """The nominal evaluations per ray the stats panel shows."""
    text = driver.find_element(By.TAG_NAME, "body").text
    return int(re.search(r"evaluations per ray: (\d+) nominal", text).group(1))


def wait_for(driver, check, timeout: float = 60.0, what: str = ""):
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = check()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(
        f"timed out waiting for {what}: {driver.find_element(By.TAG_NAME, 'body').text[:500]}"
    )


def square_canvas(driver) -> None:
    """Resize the window until the 3D canvas is square (a square frame then fills it however
    the page fits the image to it)."""
    for _ in range(3):
        r = driver.find_element(By.TAG_NAME, "canvas").rect
        if abs(r["width"] - r["height"]) <= 1:
            return
        size = driver.get_window_size()
        driver.set_window_size(size["width"], size["height"] + int(r["width"] - r["height"]))
        time.sleep(0.5)


def canvas_image(driver, tmp_path: Path, name: str) -> np.ndarray:
    """The 3D canvas as seen on screen [H, W, 3] float in [0, 1] (from a screenshot)."""
    import imageio.v3 as iio

    path = tmp_path / f"{name}.png"
    driver.save_screenshot(str(path))
    shot = iio.imread(path)[..., :3].astype(np.float64) / 255
    canvas = driver.find_element(By.TAG_NAME, "canvas")
    r = canvas.rect
    x, y, w, h = (int(round(r[k])) for k in ("x", "y", "width", "height"))
    assert abs(w - h) <= 2, f"the canvas is {w}×{h}, not square"
    return shot[y : y + h, x : x + w]


def downsample(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Area-average ``image`` [H, W, 3] to [height, width, 3]."""
    rows = np.linspace(0, image.shape[0], height + 1).astype(int)
    cols = np.linspace(0, image.shape[1], width + 1).astype(int)
    out = np.zeros((height, width, 3))
    for i in range(height):
        for j in range(width):
            out[i, j] = image[rows[i] : rows[i + 1], cols[j] : cols[j + 1]].mean((0, 1))
    return out


def test_viewer_in_headless_chromium(tiny_run, browser, tmp_path):
    from autoint_cli.runs import open_run
    from autoint_cli.viewer.frames import render_frame

    proc, url = start_viewer(tiny_run)
    try:
        browser.get(url)
        square_canvas(browser)
        first = wait_for(browser, lambda: stats(browser), 90, "the first frame")
        # the first camera is test view 0: wait for its full-size (32×32) frame
        wait_for(browser, lambda: (s := stats(browser)) and s[2:4] == (32, 32), 30, "32×32")
        time.sleep(1.0)  # the image lands after the stats
        shown = canvas_image(browser, tmp_path, "first")
        run = open_run(tiny_run, "cpu")
        i = int(run.source.scene.splits["test"][0])
        expected = render_frame(
            run.model, run.source, run.source.scene.poses[i], run.source.scene.intrinsics[i],
            run.options(), run.device,
        ).rgb  # fmt: skip
        # the frame fills the canvas; the panel covers its right side: compare the left half
        small = downsample(shown, 32, 32)[:, :14]
        want = expected[:, :14]
        assert want.std() > 0.05  # the scene is in view: a blank canvas would not match
        assert small.std() > 0.05, "the canvas is blank"
        corr = np.corrcoef(small.reshape(-1), want.reshape(-1))[0, 1]
        assert corr > 0.9, f"the page does not show the server's frame (correlation {corr:.2f})"
        assert np.abs(small - want).mean() < 0.08
        assert first[4] == 8  # the trained N

        # drag the camera: a new frame, a new image
        before = stats(browser)[0]
        canvas = browser.find_element(By.TAG_NAME, "canvas")
        chain = ActionChains(browser).move_to_element_with_offset(canvas, -200, 0)
        chain.click_and_hold()
        for _ in range(6):
            chain.move_by_offset(25, 5).pause(0.05)
        chain.release().perform()
        wait_for(browser, lambda: stats(browser)[0] > before + 1, 30, "a frame after the drag")
        time.sleep(1.0)
        moved = downsample(canvas_image(browser, tmp_path, "moved"), 32, 32)[:, :14]
        assert np.abs(moved - small).mean() > 0.01, "the camera moved but the image did not"

        # the N slider to 64: N, evaluations and frame time follow
        ms_8, evals_8 = stats(browser)[1], nominal(browser)
        thumb = browser.find_element(By.CSS_SELECTOR, "[role=slider]")
        thumb.click()
        thumb.send_keys(Keys.END)
        at_64 = wait_for(browser, lambda: (s := stats(browser)) and s[4] == 64 and s, 30, "N = 64")
        assert nominal(browser) >= 65 > evals_8  # N + 1 evaluations per network
        assert at_64[1] != ms_8 and at_64[1] > ms_8, (ms_8, at_64)
    finally:
        proc.terminate()
        proc.wait(10)
