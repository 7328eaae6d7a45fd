"""``report.html`` rendered by a real headless Chromium: figures decoded, page not blank."""

import re
import shutil
import subprocess

import numpy as np
import pytest

from quadsmc.studies import paper

pytestmark = pytest.mark.browser

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    if CHROMIUM is None:
        pytest.skip("chromium is not on PATH (CI installs Debian's chromium in .ci/run; "
                    "locally: apt-get install chromium)")
    out = tmp_path_factory.mktemp("browser")
    paper.run_study(out, duration=0.5, workers=2)
    return out / "report.html", out


def _chromium(args, tmp, timeout=120):
    cmd = [CHROMIUM, *FLAGS, f"--user-data-dir={tmp / 'profile'}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def test_every_image_decodes(report, tmp_path):
    html, _ = report
    r = _chromium(["--dump-dom", html.resolve().as_uri()], tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    m = re.search(r"images loaded: (\d+) of (\d+)", r.stdout)
    assert m, "the report's inline script did not run"
    ok, total = map(int, m.groups())
    from quadsmc.report.html import FIGURES

    assert total == len(FIGURES) * len(paper.VARIANTS)   # fig2-fig7 and trajectory3d
    assert ok == total, f"{total - ok} broken images"


def test_screenshot_shows_the_report(report, tmp_path):
    import matplotlib.image as mpimg

    html, _ = report
    shot = tmp_path / "shot.png"
    r = _chromium(["--window-size=1280,4000", f"--screenshot={shot}", html.resolve().as_uri()],
                  tmp_path)
    assert r.returncode == 0 and shot.exists(), r.stderr[-2000:]
    img = mpimg.imread(shot)[..., :3]
    assert img.shape[:2] == (4000, 1280)
    gray = img.mean(axis=2)
    assert gray.std() > 0.05, "blank page"
    non_white = float(np.mean(gray < 0.97))
    assert non_white > 0.03, f"almost white ({non_white:.3f})"
    # Embedded figures are large areas of plot colours (not just text): count rows in which
    # many pixels are saturated colours (the controllers' red, blue, green lines).
    sat = img.max(axis=2) - img.min(axis=2)
    colour_rows = int(np.sum((sat > 0.3).sum(axis=1) > 5))
    assert colour_rows > 200, f"no figure visible ({colour_rows} coloured rows)"
