"""The live view in a real headless Chromium: the stream plays and the numbers change.

Needs the Debian packages ``chromium`` and ``chromium-driver`` and the
``selenium`` package (the ``test`` extra); skipped when any is missing.
``TEXTLOC_LIVE_SCREENSHOT=path.png`` also writes the screenshot there (how
``examples/live_view.png`` was made).
"""

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")

pytestmark = [pytest.mark.skipif(not (CHROMIUM and CHROMEDRIVER), reason="chromium / chromedriver not installed"),
              pytest.mark.slow]


def start_demo(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, str(ROOT / "examples" / "live_demo.py"), *args], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    lines = []
    while time.monotonic() < deadline:
        line = p.stderr.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"live view: (http://\S+)", line)
        if m:
            return p, m.group(1)
    p.kill()
    p.wait()
    p.stderr.close()
    raise AssertionError("the demo did not start serving:\n" + "".join(lines))


def png_array(png: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)


@pytest.fixture
def browser(tmp_path):
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    os.environ.setdefault("SE_AVOID_STATS", "true")  # no Selenium Manager telemetry; the driver path is given
    opts = webdriver.ChromeOptions()
    opts.page_load_strategy = "eager"  # the MJPEG <img> never finishes loading: do not wait for onload
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=940,720", f"--user-data-dir={tmp_path / 'profile'}"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(30)
    yield driver
    driver.quit()


def test_live_page_streams_and_updates(browser, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    demo, url = start_demo("--input", "synth:@60", "--serve", "0", "--quiet")
    try:
        assert url.startswith("http://127.0.0.1:")
        browser.get(url)
        wait = WebDriverWait(browser, 20, poll_frequency=0.1)
        # frames arrive: the <img> decodes the MJPEG stream at the synthetic scene's size
        wait.until(lambda d: d.execute_script("return document.getElementById('view').naturalWidth") == 640)
        wait.until(lambda d: d.find_element(By.ID, "status").text == "live")
        read = lambda key: float(browser.find_element(By.ID, key).text)  # noqa: E731
        wait.until(lambda d: d.find_element(By.ID, "processed").text not in ("", "-"))
        p0 = read("processed")
        shot0 = png_array(browser.find_element(By.ID, "view").screenshot_as_png)
        time.sleep(1.5)
        wait.until(lambda d: read("processed") > p0)  # the numbers change without a reload
        assert read("fps") > 1 and read("regions") >= 1 and read("latency_ms") > 0
        wait.until(lambda d: read("tracks") >= 1)
        shot1 = png_array(browser.find_element(By.ID, "view").screenshot_as_png)
        assert shot0.shape == shot1.shape and shot0.shape[1] >= 600
        assert np.abs(shot0.astype(int) - shot1).mean() > 1  # the picture moves: new frames were shown
        # the page itself, once, for the record
        out = tmp_path / "live_view.png"
        browser.save_screenshot(str(out))
        assert png_array(out.read_bytes()).shape[1] >= 900 and out.stat().st_size > 10_000
        if os.environ.get("TEXTLOC_LIVE_SCREENSHOT"):
            shutil.copy(out, os.environ["TEXTLOC_LIVE_SCREENSHOT"])
        demo.send_signal(signal.SIGINT)  # a clean stop while a browser is connected
        rc = demo.wait(timeout=20)
        err = demo.stderr.read()
        assert rc == 0, err
        assert "stopped (Ctrl-C)" in err
        wait.until(lambda d: d.find_element(By.ID, "status").text in ("ended", "disconnected"))
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait()
        demo.stderr.close()
