"""End to end in a real browser: the annotate server, driven by headless Debian Chromium.

Needs the Debian packages chromium and chromium-driver (``apt-get install -y chromium
chromium-driver``), libosmesa6 for MuJoCo's software rendering, and the extras annotate and test.
Set PREFDATA_SCREENSHOT=docs/annotate.png to keep the page's screenshot.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from annotate_data import walker_queries

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
ROOT = Path(__file__).resolve().parents[1]


ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa"), "PYTHONPATH": str(ROOT)}


def start_server(dataset: Path | str, annotator: str, cwd: Path = ROOT, *options: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "prefdata.cli", "annotate", str(dataset), "--annotator", annotator,
                             "--port", "0", *options], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=ENV, cwd=cwd)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        m = re.search(r"open (http://\S+)", line)
        if m:
            return proc, m.group(1)
    proc.wait()
    raise AssertionError("the server did not start:\n" + "".join(lines))


def kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)


def stop(proc: subprocess.Popen) -> str:
    """Stop a server as a service manager would (SIGTERM); returns the rest of its output."""
    proc.send_signal(signal.SIGTERM)
    rest = proc.stdout.read()
    assert proc.wait(timeout=30) == 0, rest
    return rest


@pytest.fixture
def browser(tmp_path):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", f"--user-data-dir={tmp_path / 'chromium-profile'}",
                 "--window-size=820,720"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=options)
    yield driver
    driver.quit()


def wait_for(driver, answered: int, total: int):
    from selenium.webdriver.support.ui import WebDriverWait

    def ready(d):
        count = d.find_element("id", "count").text
        if not count.startswith(f"{answered} of {total} answered"):
            return False
        if d.find_element("id", "done").is_displayed():
            return True
        return "clip/" in d.find_element("id", "left").value_of_css_property("background-image")

    WebDriverWait(driver, 60, poll_frequency=0.1).until(ready)


def press(driver, key: str) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(driver).send_keys(key).perform()


def shown_query(driver) -> int:
    return int(re.search(r"query (\d+)", driver.find_element("id", "qid").text).group(1))


def test_label_pairs_in_chromium_with_clicks_keys_undo_and_restart(tmp_path, browser):
    from selenium.webdriver.common.keys import Keys

    from prefdata.annotate.collect import collect
    from prefdata.format import load

    dataset = walker_queries(tmp_path / "walker.h5", n_pairs=4, teacher="oracle")
    proc, url = start_server(dataset, "alice", ROOT, "--fps", "10")
    try:
        browser.get(url)
        wait_for(browser, 0, 4)
        assert shown_query(browser) == 0
        browser.find_element("id", "b-left").click()            # query 0: left
        wait_for(browser, 1, 4)
        press(browser, Keys.ARROW_RIGHT)                        # query 1: right
        wait_for(browser, 2, 4)
        press(browser, "e")                                     # query 2: equal ...
        wait_for(browser, 3, 4)
        browser.find_element("id", "b-undo").click()            # ... undone
        wait_for(browser, 2, 4)
        assert shown_query(browser) == 2
        if os.environ.get("PREFDATA_SCREENSHOT"):
            browser.save_screenshot(os.environ["PREFDATA_SCREENSHOT"])
        press(browser, "s")                                     # query 2: skip
        wait_for(browser, 3, 4)
        assert "1 skipped" in browser.find_element("id", "count").text

        bad = urllib.request.Request(url.replace("/a/", "/a/x").rstrip("/") + "/api/state")
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(bad, timeout=10)
        assert e.value.code == 403
        log = dataset.with_name(dataset.name + ".annotations") / "alice.jsonl"
        before = log.read_bytes()
        post = urllib.request.Request(url + "api/answer", data=json.dumps({"query": 99, "answer": "left"}).encode(),
                                      headers={"Content-Type": "application/json"}, method="POST")
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(post, timeout=10)
        assert e.value.code == 404
        assert log.read_bytes() == before
    finally:
        kill(proc)

    # A killed server loses nothing and resumes at the first unanswered query.
    proc, url = start_server(dataset, "alice", ROOT, "--fps", "10")
    try:
        browser.get(url)
        wait_for(browser, 3, 4)
        assert shown_query(browser) == 3
        press(browser, Keys.ARROW_LEFT)                         # query 3: left
        wait_for(browser, 4, 4)
        assert browser.find_element("id", "done").is_displayed()
        assert "every answer given is saved" in stop(proc)
    finally:
        kill(proc)

    out = collect(dataset, tmp_path / "labelled.h5")
    with load(out) as ds:
        t = ds.table
        assert ds.attrs["annotators"][0]["name"] == "alice"
        assert t.annotator.tolist() == [0, 0, 0]
        queries = ds.queries
        assert t.seg.tolist() == queries[[0, 1, 3]].tolist()
        assert t.label.tolist() == [[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]]
        assert ds.attrs["n_skipped"] == 1


# Draws the clip onto a canvas in the page and reports its size and how many distinct colours it has.
_LOAD_CLIP = """
const [url, done] = arguments;
const img = new Image();
img.onload = () => {
  const c = document.createElement("canvas");
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext("2d");
  g.drawImage(img, 0, 0);
  const px = g.getImageData(0, 0, c.width, c.height).data;
  const colours = new Set();
  for (let i = 0; i < px.length; i += 4 * 97) colours.add(px[i] + "," + px[i + 1] + "," + px[i + 2]);
  done({width: c.width, height: c.height, colours: colours.size});
};
img.onerror = () => done({error: "the clip did not load"});
img.src = url;
"""


def test_readme_commands_with_a_relative_path_show_clips(tmp_path, browser):
    """README: `prefdata pairs ...` then `prefdata annotate q.h5 --annotator alice`, run in a working
    folder with relative paths (sizes cut down; --port 0 so that parallel runs do not collide)."""
    made = subprocess.run([sys.executable, "-m", "prefdata.cli", "pairs", "--env", "walker", "--n", "2", "--episodes",
                           "1", "--heldout", "0", "--teacher", "none", "--out", "q.h5"],
                          check=False, capture_output=True, text=True, env=ENV, cwd=tmp_path)
    assert made.returncode == 0, made.stderr
    proc, url = start_server("q.h5", "alice", tmp_path)
    try:
        browser.get(url)
        wait_for(browser, 0, 2)
        clip = re.search(r'url\("?([^")]+)"?\)', browser.find_element("id", "left").value_of_css_property(
            "background-image")).group(1)
        with urllib.request.urlopen(clip, timeout=120) as r:
            jpeg = r.read()
        assert r.status == 200 and jpeg[:2] == b"\xff\xd8" and len(jpeg) > 1000
        browser.set_script_timeout(120)
        seen = browser.execute_async_script(_LOAD_CLIP, clip)
        assert "error" not in seen and seen["width"] > 0 and seen["height"] > 0
        assert seen["colours"] > 1, "the clip is a single colour"
    finally:
        kill(proc)
