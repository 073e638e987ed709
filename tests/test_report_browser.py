"""The short report's index.html in a real browser: headless Chromium (Debian's package).

Chromium is driven through its DevTools protocol over a websocket (tornado's client, a
dependency of ipykernel already): no browser download, no driver binary. The test loads
the page from disk, waits for the load event, then asserts that every image decoded
(``naturalWidth > 0``), that every local link resolves (the file exists; an ``#anchor`` names
an element of its page) and that nothing was logged as an error (console, exceptions,
failed loads). The executed notebook pages are loaded too: their local links and images
must resolve as well (their console is not checked: nbconvert's template loads MathJax
from a CDN, which an offline machine cannot reach). A full-page screenshot of the index is
kept as an artifact: in ``$WORKBENCH_ARTIFACTS`` when set (a CI job's artifact folder),
else in pytest's temporary directory; its path is printed even under output capture.
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest
from test_report import build_short_report

CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(n)), None)
# One worker builds the short report and runs every test of it (pytest-xdist's group).
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("report"),
              pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (Debian: "
                                 "apt-get install chromium; .ci/run installs it as root)")]
websocket = pytest.importorskip("tornado.websocket", reason="tornado (the [test] extra)")

# What the page reports about itself once loaded.
_INSPECT = """JSON.stringify({
  images: [...document.images].map(i => ({src: i.getAttribute('src'), complete: i.complete,
                                         width: i.naturalWidth})),
  links: [...document.querySelectorAll('a[href]')].map(a => a.getAttribute('href')),
  ids: [...document.querySelectorAll('[id]')].map(e => e.id),
  height: document.documentElement.scrollHeight, title: document.title})"""


class DevTools:
    """The few DevTools calls the test needs, on one page session (flattened protocol)."""

    def __init__(self, connection):
        self.connection, self.next_id, self.events, self.session = connection, 0, [], None

    async def call(self, method: str, timeout: float = 60.0, **params):
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params}
        if self.session and not method.startswith("Target."):
            message["sessionId"] = self.session
        await self.connection.write_message(json.dumps(message))
        end = time.monotonic() + timeout
        while True:
            reply = await self._read(end)
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    async def wait_for(self, event: str, timeout: float = 60.0):
        end = time.monotonic() + timeout
        seen = [e for e in self.events if e["method"] == event]
        while not seen:
            await self._read(end)
            seen = [e for e in self.events if e["method"] == event]
        return seen[0]

    async def _read(self, end: float) -> dict:
        raw = await asyncio.wait_for(self.connection.read_message(),
                                     max(end - time.monotonic(), 0.01))
        if raw is None:
            raise RuntimeError("chromium closed the DevTools connection")
        message = json.loads(raw)
        if "method" in message:
            self.events.append(message)
        return message


def _start_chromium(profile: Path) -> tuple[subprocess.Popen, str]:
    argv = [CHROMIUM, "--headless=new", "--remote-debugging-port=0",
            f"--user-data-dir={profile}", "--no-first-run", "--no-default-browser-check",
            "--disable-gpu", "--disable-extensions", "--allow-file-access-from-files",
            "about:blank"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        argv.insert(1, "--no-sandbox")  # Chromium refuses to run its sandbox as root
    # Its own process group: Chromium's helpers (zygote, renderers, crash handler) are
    # stopped with it, and none writes into the profile after the test removed it.
    process = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    port_file = profile / "DevToolsActivePort"
    end = time.monotonic() + 60
    while time.monotonic() < end and process.poll() is None:
        if port_file.is_file() and len(port_file.read_text().split()) == 2:
            port, path = port_file.read_text().split()
            return process, f"ws://127.0.0.1:{port}{path}"
        time.sleep(0.1)
    _stop(process)
    pytest.fail("chromium did not open its DevTools port within 60 s")


def _stop(process: subprocess.Popen) -> None:
    """Chromium and every helper process it started (its process group), waited for."""
    import signal
    for signum in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(process.pid, signum)
        except ProcessLookupError:
            break
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            continue
        time.sleep(0.2)  # the group's other members leave after the leader


async def _inspect(pages: list[tuple[str, Path | None]], ws: str
                   ) -> list[tuple[dict, list[dict]]]:
    """Load each ``(url, screenshot)`` in a page of its own over one DevTools connection;
    per page what it reports about itself and the errors logged."""
    connection = await websocket.websocket_connect(ws, max_message_size=256 * 2**20)
    tools = DevTools(connection)
    try:
        return [await _inspect_page(tools, url, screenshot) for url, screenshot in pages]
    finally:
        connection.close()
        await asyncio.sleep(0.2)  # let the close finish before the loop ends


async def _inspect_page(tools: DevTools, url: str, screenshot: Path | None
                        ) -> tuple[dict, list[dict]]:
    tools.session = None
    target = await tools.call("Target.createTarget", url="about:blank")
    attached = await tools.call("Target.attachToTarget", targetId=target["targetId"],
                                flatten=True)
    tools.session = attached["sessionId"]
    for domain in ("Page", "Runtime", "Log"):
        await tools.call(f"{domain}.enable")
    await tools.call("Emulation.setDeviceMetricsOverride", width=1280, height=900,
                     deviceScaleFactor=1, mobile=False)
    tools.events.clear()
    await tools.call("Page.navigate", url=url)
    await tools.wait_for("Page.loadEventFired")
    result = await tools.call("Runtime.evaluate", expression=_INSPECT, returnByValue=True)
    page = json.loads(result["result"]["value"])
    if screenshot is not None:
        await tools.call("Emulation.setDeviceMetricsOverride", width=1280,
                         height=min(int(page["height"]), 16384), deviceScaleFactor=1,
                         mobile=False)
        shot = await tools.call("Page.captureScreenshot", format="png")
        screenshot.write_bytes(base64.b64decode(shot["data"]))
    errors = [e for e in tools.events if
              e["method"] == "Runtime.exceptionThrown"
              or (e["method"] == "Runtime.consoleAPICalled"
                  and e["params"]["type"] in ("error", "assert"))
              or (e["method"] == "Log.entryAdded"
                  and e["params"]["entry"]["level"] == "error")]
    await tools.call("Target.closeTarget", targetId=target["targetId"])
    return page, errors


@pytest.fixture(scope="module")
def short_report(tmp_path_factory):
    return build_short_report(tmp_path_factory)


def _artifacts(tmp_path_factory) -> Path:
    """Where the screenshot is kept: ``$WORKBENCH_ARTIFACTS`` (created) or a pytest
    temporary directory."""
    folder = os.environ.get("WORKBENCH_ARTIFACTS")
    if folder:
        path = Path(folder)
        path.mkdir(parents=True, exist_ok=True)
        return path
    return tmp_path_factory.mktemp("browser")


def _unresolved(page_file: Path, page: dict) -> list[str]:
    """Local links of a page that name no file, or an anchor its target does not have."""
    out = []
    for href in page["links"]:
        parsed = urlparse(href)
        if parsed.scheme in ("http", "https", "mailto", "data"):
            continue
        target = (page_file.parent / unquote(parsed.path)) if parsed.path else page_file
        if not target.is_file():
            out.append(href)
        elif parsed.fragment and target == page_file and parsed.fragment not in page["ids"]:
            out.append(href)
    return out


def _local_images(page: dict) -> list[dict]:
    return [i for i in page["images"]
            if urlparse(i["src"] or "").scheme in ("", "file", "data")]


def test_index_in_headless_chromium(short_report, tmp_path_factory, capsys):
    from workbench.report.notebook_run import NOTEBOOKS
    index = short_report / "index.html"
    screenshot = _artifacts(tmp_path_factory) / "report-index.png"
    notebook_pages = [short_report / n.replace(".ipynb", ".html") for n in NOTEBOOKS]
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
        process, ws = _start_chromium(Path(profile))
        try:
            (page, errors), *pages = asyncio.run(_inspect(
                [(index.as_uri(), screenshot), *((p.as_uri(), None) for p in notebook_pages)],
                ws))
            notebooks = {p.name: seen for p, (seen, _) in zip(notebook_pages, pages,
                                                              strict=True)}
        finally:
            _stop(process)
    with capsys.disabled():  # shown without -s: where a CI user finds the screenshot
        print(f"\nscreenshot of the report's index: {screenshot}")
    assert page["title"].startswith("Verification report")
    assert screenshot.stat().st_size > 10_000  # a rendered page, not an empty canvas

    # Every image decoded: Fig. 3, Fig. 4 a-d, Fig. 5 and the baselines at least.
    sources = {i["src"] for i in page["images"]}
    assert {"fig3.png", "fig4a.png", "fig4b.png", "fig4c.png", "fig4d.png", "fig5.png",
            "compare.png"} <= sources
    broken = [i for i in page["images"] if not (i["complete"] and i["width"] > 0)]
    assert broken == []

    # Every local link resolves: the file exists, an anchor names an element.
    assert page["links"] and _unresolved(index, page) == []
    assert errors == [], errors

    # The notebook pages: titled, their local links (the way back to the index, the
    # anchors of their table of contents) resolve and their figures decode.
    for name, nb_page in notebooks.items():
        assert nb_page["title"] and nb_page["title"] != "Notebook", name
        assert "index.html" in nb_page["links"], name
        assert _unresolved(short_report / name, nb_page) == [], name
        images = _local_images(nb_page)
        assert [i for i in images if not (i["complete"] and i["width"] > 0)] == [], name
    assert sum(len(_local_images(p)) for p in notebooks.values()) > 5  # their figures
