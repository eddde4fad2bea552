"""The web page in headless Chromium (Debian's chromium + chromium-driver, via Selenium).

The server runs in a thread of this process on a free loopback port; the test chooses a
shipped SYNTHETIC sample, reads the tension, then chooses a garbage file and expects an error.
Skipped, with the reason, where Chromium or its driver is not installed.
"""

from __future__ import annotations

import shutil
import socket
import threading
import time
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
if not (Path(CHROMIUM).is_file() and Path(DRIVER).is_file()):
    pytest.skip("browser test needs Debian's chromium and chromium-driver "
                "(apt-get install -y chromium chromium-driver); not found",
                allow_module_level=True)
webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed")
uvicorn = pytest.importorskip("uvicorn")

from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support import expected_conditions as EC  # noqa: E402
from selenium.webdriver.support.ui import Select, WebDriverWait  # noqa: E402

from estimator.service.app import Settings, create_app  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[1] / "sample_signals" / "M12x260" / "step_05.wav"
TRUE_KN = 15.0  # the SYNTHETIC sample's tension (sample_signals/M12x260/manifest.csv)
WAIT_S = 90


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("browser-data"), workers=0))
    port = _free_port()
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not srv.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("the test server did not start")
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    srv.should_exit = True
    thread.join(timeout=10)


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=1200,1600",
                 # a fake microphone (a beeping tone) that needs no permission prompt
                 "--use-fake-device-for-media-stream", "--use-fake-ui-for-media-stream",
                 f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}"):
        opts.add_argument(flag)
    drv = webdriver.Chrome(service=Service(DRIVER), options=opts)
    drv.set_page_load_timeout(WAIT_S)
    yield drv
    drv.quit()


@pytest.mark.slow
def test_page_estimates_a_sample_and_shows_errors(server, browser, tmp_path):
    browser.get(server + "/")
    wait = WebDriverWait(browser, WAIT_S)
    wait.until(lambda d: len(Select(d.find_element(By.NAME, "bolt")).options) >= 2)
    Select(browser.find_element(By.NAME, "bolt")).select_by_value("M12x260")
    # choosing a file starts the estimate (the "estimate" button runs it again)
    browser.find_element(By.CSS_SELECTOR, "input[type=file]").send_keys(str(SAMPLE))
    tension = wait.until(EC.visibility_of_element_located(
        (By.CSS_SELECTOR, '[data-testid="tension"]')))
    wait.until(lambda d: "kN" in tension.text)
    import httpx

    stored = httpx.get(server + "/v1/results?limit=1").json()[0]["result"]["tension_kN"]
    assert tension.text == f"{stored['median']:.2f} kN"  # the page shows the API's number
    lo, hi = (float(x) for x in browser.find_element(
        By.CSS_SELECTOR, '[data-testid="interval"]').text.split()[3:6:2])
    assert lo < TRUE_KN < hi  # the SYNTHETIC sample's tension is inside the shown interval
    # the spectrum marks mode 1 and the density has its shaded interval
    wait.until(lambda d: d.find_elements(By.CSS_SELECTOR, "#spectrum .mode-label"))
    assert "mode 1" in browser.find_element(By.CSS_SELECTOR, "#spectrum .mode-label").text
    assert browser.find_elements(By.CSS_SELECTOR, "#density polygon.ci90")
    assert "Model check" in browser.find_element(
        By.CSS_SELECTOR, '[data-testid="model-check"]').text or browser.find_element(
        By.CSS_SELECTOR, '[data-testid="model-check"]').text.startswith("Estimated")
    wait.until(lambda d: d.find_elements(By.CSS_SELECTOR, "#history tbody tr"))
    browser.save_screenshot(str(tmp_path / "page_result.png"))
    assert (tmp_path / "page_result.png").stat().st_size > 10_000

    garbage = tmp_path / "garbage.wav"
    garbage.write_bytes(b"this is not a recording")
    picker = browser.find_element(By.CSS_SELECTOR, "input[type=file]")
    browser.execute_script("arguments[0].value = '';", picker)
    picker.send_keys(str(garbage))
    err = wait.until(EC.visibility_of_element_located((By.CSS_SELECTOR,
                                                       '[data-testid="error"]')))
    wait.until(lambda d: "garbage.wav" in err.text)
    browser.save_screenshot(str(tmp_path / "page_error.png"))
    assert (tmp_path / "page_error.png").is_file()


@pytest.mark.slow
def test_microphone_recording_is_uploaded_as_wav(server, browser):
    """The fake microphone's tone is recorded, encoded as WAV in the page and estimated: the
    server reads it (a result, or a signal-level error), never 'not a WAV'."""
    import httpx

    browser.get(server + "/")
    wait = WebDriverWait(browser, WAIT_S)
    wait.until(lambda d: len(Select(d.find_element(By.NAME, "bolt")).options) >= 2)
    before = len(httpx.get(server + "/v1/results?limit=1000").json())
    browser.find_element(By.CSS_SELECTOR, '[data-testid="record"]').click()
    wait.until(lambda d: len(httpx.get(server + "/v1/results?limit=1000").json()) > before)
    rec = httpx.get(server + "/v1/results?limit=1").json()[0]
    assert rec["name"].startswith("tap_") and rec["name"].endswith(".wav")
    res = rec["result"]
    if res["status"] == "error":
        assert "WAV" not in res["error"] and "truncated" not in res["error"]
        err = wait.until(EC.visibility_of_element_located(
            (By.CSS_SELECTOR, '[data-testid="error"]')))
        assert rec["name"] in err.text
    else:
        assert "kN" in browser.find_element(By.CSS_SELECTOR, '[data-testid="tension"]').text


@pytest.mark.slow
def test_docs_render_offline(server, browser):
    """/docs draws every operation from the vendored Swagger UI (no CDN)."""
    browser.get(server + "/docs")
    wait = WebDriverWait(browser, WAIT_S)
    wait.until(lambda d: len(d.find_elements(By.CSS_SELECTOR, ".opblock")) >= 8)
    paths = {e.text for e in browser.find_elements(By.CSS_SELECTOR, ".opblock-summary-path")}
    assert {"/v1/health", "/v1/estimate", "/v1/jobs", "/v1/results"} <= paths
