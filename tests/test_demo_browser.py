"""The demo in a real browser: headless Debian Chromium driven by Selenium (no driver download).

Opens the page, clicks an example, shortens it (duration and steps, as a user would), clicks
Generate, waits until the video element has a source, saves ``test-artifacts/demo.png`` and
checks that the page fetched nothing from outside 127.0.0.1 (fonts, CDN scripts, analytics).
Skipped when ``/usr/bin/chromium`` or ``chromedriver`` is missing.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from urllib.parse import urlparse

import pytest
from conftest import free_port

os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")
os.environ["SE_OFFLINE"] = "true"  # selenium-manager must not try to download a driver

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path(shutil.which("chromedriver") or "/usr/bin/chromedriver")
ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not (CHROMIUM.is_file() and CHROMEDRIVER.is_file()),
        reason="needs Debian chromium + chromium-driver (apt-get install -y chromium chromium-driver)",
    ),
]

webdriver = pytest.importorskip("selenium.webdriver")
pytest.importorskip("gradio")
from selenium.webdriver.chrome.options import Options  # noqa: E402
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.common.keys import Keys  # noqa: E402
from selenium.webdriver.support import expected_conditions as EC  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402
from test_demo import SMALL_VIDEO, model_dir_or_stand_in  # noqa: E402

from justlmd.demo import app  # noqa: E402


@pytest.fixture(scope="module")
def url(tmp_path_factory):
    model = model_dir_or_stand_in(tmp_path_factory.mktemp("browser_model"))
    demo = app.build_demo(model, output_root=tmp_path_factory.mktemp("browser_out"), video_size=SMALL_VIDEO)
    port = free_port()
    demo.launch(
        server_name="127.0.0.1", server_port=port, prevent_thread_lock=True, quiet=True, **app.LAUNCH_KWARGS
    )
    try:
        yield f"http://127.0.0.1:{port}/"
    finally:
        demo.close()


@pytest.fixture
def driver():
    profile = tempfile.mkdtemp(prefix="justlmd-chromium-")
    opts = Options()
    opts.binary_location = str(CHROMIUM)
    for arg in (
        "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-dev-shm-usage",
        "--enable-unsafe-swiftshader", "--window-size=1400,1900", "--mute-audio",
        "--autoplay-policy=no-user-gesture-required", f"--user-data-dir={profile}",
    ):  # fmt: skip
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"performance": "ALL", "browser": "ALL"})
    drv = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _set_number(drv, container_css: str, value: str) -> None:
    """Type ``value`` into the number box of the gradio slider/number inside ``container_css``."""
    box = drv.find_element(By.CSS_SELECTOR, f"{container_css} input[type=number]")
    drv.execute_script("arguments[0].scrollIntoView({block: 'center'});", box)
    box.send_keys(Keys.CONTROL, "a")
    box.send_keys(value, Keys.TAB)


def _requested_hosts(drv) -> set[str]:
    hosts = set()
    for entry in drv.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg.get("method") == "Network.requestWillBeSent":
            u = urlparse(msg["params"]["request"]["url"])
            if u.scheme in ("http", "https", "ws", "wss"):
                hosts.add(u.hostname or "")
    return hosts


def test_example_generate_and_screenshot(url, driver):
    wait = WebDriverWait(driver, 120)
    driver.get(url)
    wait.until(EC.presence_of_element_located((By.ID, "jl-examples")))
    assert "JustLMD" in driver.title
    body = driver.find_element(By.TAG_NAME, "body").text
    assert "synthetic" in body.lower() and "LMD-Synth" in body

    example = wait.until(
        EC.element_to_be_clickable((By.XPATH, "//*[@id='jl-examples']//button[contains(., 'synthetic')]"))
    )
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", example)
    example.click()
    # the example fills the lyrics box and loads the song into the audio player
    wait.until(
        lambda d: "[00:" in d.find_element(By.CSS_SELECTOR, "#jl-lyrics textarea").get_attribute("value")
    )
    wait.until(
        lambda d: d.find_elements(By.CSS_SELECTOR, "#jl-song audio[src], #jl-song [data-testid*=waveform]")
    )

    # a short, few-step run, as a user in a hurry would set it
    _set_number(driver, "#jl-duration", "3")
    driver.find_element(By.XPATH, "//button[contains(., 'Advanced')]").click()
    wait.until(EC.visibility_of_element_located((By.CSS_SELECTOR, "#jl-steps input[type=number]")))
    _set_number(driver, "#jl-steps", "3")
    time.sleep(0.5)  # let the inputs' change events reach the app state

    generate = driver.find_element(By.ID, "jl-generate")
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'});", generate)
    generate.click()
    # while it runs the button is disabled and the status line (next to it) shows the progress
    WebDriverWait(driver, 10, poll_frequency=0.05).until(lambda d: not _button(d).is_enabled())
    seen: list[str] = []

    def video_ready(d) -> bool:
        seen.append(d.find_element(By.ID, "jl-status").text)
        v = d.find_elements(By.CSS_SELECTOR, "#jl-video video")
        return bool(v and v[0].get_attribute("src"))

    WebDriverWait(driver, 240, poll_frequency=0.05).until(video_ready)
    assert any("diffusion step" in s or "Rendering the video: frame" in s for s in seen), seen
    WebDriverWait(driver, 60).until(lambda d: "of dance" in d.find_element(By.ID, "jl-status").text)
    status = driver.find_element(By.ID, "jl-status").text
    assert "3.0 s of dance" in status, status
    WebDriverWait(driver, 60).until(
        lambda d: (
            d.find_elements(By.CSS_SELECTOR, "#jl-timeline img[src]")
            and d.find_elements(By.CSS_SELECTOR, "#jl-files a, #jl-files [download]")
        )
    )
    time.sleep(2.0)  # the video shows a frame
    # The 3D view draws the dancer: a canvas whose pixels are not all the background colour.
    drawn = WebDriverWait(driver, 30).until(
        lambda d: d.execute_script(
            """
            const c = document.querySelector('#jl-model3d canvas');
            if (!c || !c.width || !c.getAttribute('data-motion')) return null;
            const px = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
            let lit = 0;
            for (let i = 0; i < px.length; i += 4) {
              if (Math.abs(px[i] - 0x1f) + Math.abs(px[i + 1] - 0x21) + Math.abs(px[i + 2] - 0x29) > 60) lit++;
            }
            return lit / (px.length / 4) > 0.003 ? lit / (px.length / 4) : null;
            """
        )
    )
    assert drawn > 0.003, drawn
    driver.execute_script("window.scrollTo(0, 0);")

    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "demo.png"
    full = driver.execute_script("return document.documentElement.scrollHeight")
    driver.set_window_size(1400, max(1200, min(int(full) + 200, 4000)))
    time.sleep(0.5)
    assert driver.save_screenshot(str(shot))
    assert shot.stat().st_size > 50_000

    external = {h for h in _requested_hosts(driver) if h not in ("127.0.0.1", "localhost")}
    assert not external, f"the page fetched from the network: {sorted(external)}"

    # a duration over the cap is refused with the cap stated (not clamped), and the error stays
    # in the status line after the pop-up has gone; the button is usable again
    driver.set_window_size(1400, 1900)
    WebDriverWait(driver, 30).until(lambda d: _button(d).is_enabled())
    _set_number(driver, "#jl-duration", "100")
    time.sleep(0.5)
    _button(driver).click()
    WebDriverWait(driver, 60).until(lambda d: "Too long" in d.find_element(By.ID, "jl-status").text)
    time.sleep(11.0)  # gradio's error pop-up lasts 10 s
    status = driver.find_element(By.ID, "jl-status").text
    assert "Duration 100 s is too long" in status and "at most 60 s" in status, status
    assert (
        driver.find_element(By.CSS_SELECTOR, "#jl-duration input[type=number]").get_attribute("value")
        == "100"
    )
    assert _button(driver).is_enabled()
    assert "Error" not in driver.find_element(By.ID, "jl-video").text  # no stale red pill in the video box


def _button(drv):
    return drv.find_element(By.CSS_SELECTOR, "#jl-generate")
