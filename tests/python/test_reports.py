"""The HTML reports opened in a real browser: headless Chromium (Debian's `chromium`;
`scripts/test` installs it) loads the calibration report and the reconstruction report,
the page's own check says every plot was drawn with a size, the console stays silent, and a
screenshot is saved in `target/report-screenshots/` to look at."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from primas_cli import primas_binary

ROOT = Path(__file__).resolve().parents[2]
SHOTS = ROOT / "target" / "report-screenshots"


def chromium():
    found = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if not found:
        pytest.skip("no Chromium on this machine (scripts/test installs Debian's chromium)")
    return found


def primas(*args):
    return subprocess.run([primas_binary(), *map(str, args)], check=True, capture_output=True, text=True).stdout


def open_in_chromium(page: Path, screenshot: Path):
    """The page's DOM after it ran, and what Chromium logged, with a screenshot."""
    browser = chromium()
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--enable-logging=stderr",
             "--v=0", "--virtual-time-budget=3000"]
    url = page.resolve().as_uri()
    dom = subprocess.run([browser, *flags, "--dump-dom", url], capture_output=True, text=True, timeout=120)
    shot = subprocess.run([browser, *flags, "--window-size=1200,2600", f"--screenshot={screenshot}", url],
                          capture_output=True, text=True, timeout=120)
    return dom.stdout, dom.stderr + shot.stderr


def check_page(page: Path, name: str, plots_at_least: int):
    SHOTS.mkdir(parents=True, exist_ok=True)
    shot = SHOTS / f"{name}.png"
    dom, log = open_in_chromium(page, shot)
    body = re.search(r"<body([^>]*)>", dom)
    assert body, dom[:500]
    plots = int(re.search(r'data-plots="(\d+)"', body.group(1)).group(1))
    empty = int(re.search(r'data-empty-plots="(\d+)"', body.group(1)).group(1))
    assert plots >= plots_at_least and empty == 0, body.group(0)
    console = [line for line in log.splitlines() if "CONSOLE" in line or "Uncaught" in line]
    assert not console, console
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000, f"{shot}: {len(data)} bytes"
    return dom


def test_calibration_report_renders(tmp_path):
    primas("simulate", "--scene", "plate", "--frames", "12", "--fast", "--out", tmp_path / "plate.bin")
    primas("record", "--input", tmp_path / "plate.bin", "--out", tmp_path / "plate.mcap")
    primas("calibrate", tmp_path / "plate.mcap", "--method", "plate", "--out", tmp_path / "plate.json",
           "--report", tmp_path / "report")
    dom = check_page(tmp_path / "report" / "index.html", "calibration", plots_at_least=6 * 2 + 1)
    assert "covered" in dom and "Plate calibration" in dom


def test_reconstruction_report_renders(tmp_path):
    primas("simulate", "--scene", "walk", "--frames", "200", "--fast", "--out", tmp_path / "walk.bin",
           "--truth", tmp_path / "truth")
    primas("record", "--input", tmp_path / "walk.bin", "--out", tmp_path / "walk.mcap")
    out = primas("reconstruct", tmp_path / "walk.mcap", "--cameras", tmp_path / "truth" / "true-cameras.json",
                 "--out", tmp_path / "tracks.mcap", "--report", tmp_path / "report")
    assert "report:" in out
    dom = check_page(tmp_path / "report" / "index.html", "reconstruction", plots_at_least=4)
    assert "Per marker" in dom and "T0000" in dom
