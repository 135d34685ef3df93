"""The operator's web view in a real headless Chromium (Debian's ``chromium``, driven by
Playwright's Python API): ``loiter-sitl serve`` as its own process, the page loads with
the token from its URL, shows the vehicles moving, and a click on a loiter UAV's
reinsert button leads to a decision and a merge on the page, and a main-lane UAV's
divert button sends it into a free slot. Screenshots go to
``LOITER_ARTIFACTS`` (default ``artifacts/``), for CI to keep."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from bridge.serve.audit import read_audit
from tests.test_serve import free_port, start_serve

CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
ARTIFACTS = Path(os.environ.get("LOITER_ARTIFACTS", "artifacts"))
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
"""Flags this sandboxed machine needs (no network beyond loopback; running as root)."""

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        shutil.which(CHROMIUM) is None,
        reason=f"no Chromium at {CHROMIUM} (Debian: apt-get install chromium; .ci/run does)",
    ),
]


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    port = free_port()
    audit = tmp_path / "audit.jsonl"
    proc = start_serve(tmp_path, port, 3)
    try:
        assert proc.stdout is not None
        url = ""
        while not url:
            line = proc.stdout.readline()
            assert line, proc.stderr.read() if proc.stderr else "serve exited"
            m = re.search(r"(http://\S+#token=\S+)", line)
            url = m.group(1) if m else ""
        yield url, audit
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_page_shows_the_fleet_and_a_click_reinserts(served: tuple[str, Path]) -> None:
    from playwright.sync_api import expect, sync_playwright

    url, audit = served
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 800})
            page.goto(url)
            expect(page.locator("#title")).to_have_text("loiter-sitl: serve-sim", timeout=30_000)
            # Every vehicle listed, and the clock and the vehicles moving.
            expect(page.locator("#vehicles tbody tr")).to_have_count(14, timeout=30_000)
            t0 = float(page.locator("#t").inner_text())
            page.wait_for_function(f"Number(document.getElementById('t').textContent) > {t0 + 2}")
            assert "token=" not in page.url  # taken from the address, kept by the page
            page.screenshot(path=str(ARTIFACTS / "serve_loaded.png"))
            # The divert button of main-lane UAV 10 (far upstream): into a free slot.
            page.locator("#veh-10 button[data-act=divert]").click()
            expect(page.locator("#answer")).to_contain_text("accepted: slot", timeout=10_000)
            expect(page.locator("#veh-10 .phase")).to_have_text("incoming", timeout=10_000)
            # The reinsert button of loiter UAV 11: a decision, then its merge.
            page.locator("#veh-11 button[data-act=reinsert]").click()
            expect(page.locator("#answer")).to_contain_text("accepted", timeout=10_000)
            decision = page.locator("#timeline .row.decision").first
            expect(decision).to_contain_text("decision", timeout=60_000)
            expect(page.locator("#timeline .ev-left_loiter")).to_have_count(1, timeout=30_000)
            page.screenshot(path=str(ARTIFACTS / "serve_outgoing.png"))
            expect(page.locator("#timeline .ev-merged")).to_have_count(1, timeout=90_000)
            expect(page.locator("#veh-11 .phase")).to_have_text("main", timeout=10_000)
            page.screenshot(path=str(ARTIFACTS / "serve_merged.png"))
            # UAV 10 reaches I and is in its slot.
            expect(page.locator("#timeline .ev-entered_loiter")).to_have_count(1, timeout=120_000)
            expect(page.locator("#veh-10 .phase")).to_have_text("loiter", timeout=10_000)
            page.screenshot(path=str(ARTIFACTS / "serve_diverted.png"))
            # The least separation shown is not under d_s.
            assert "bad" not in (page.locator("#sep").get_attribute("class") or "")
        finally:
            browser.close()
    records = read_audit(audit)
    clicks = [r for r in records if r["record"] == "command"]
    assert [(c["command"], c["vehicle"], c["accepted"]) for c in clicks] == [
        ("divert", 10, True),
        ("reinsert", 11, True),
    ]
