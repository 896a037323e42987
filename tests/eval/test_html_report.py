"""``report.html``: one page per run, failures first, artefacts found after the run directory moved, and a
screenshot from a headless browser showing the tables and an episode's picture (Debian's chromium, which
``make install`` installs)."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from hiwe.eval.html import HTML_FILE, locate, write_html
from hiwe.eval.report import render
from hiwe.eval.store import ResultStore

MAGENTA = (255, 0, 255)


def _records(run_dir, n: int = 6) -> list[dict]:
    """``n`` episodes of one variant, the odd ones failing at grasp; each has a points picture (a magenta block) and
    the failures a video and a recording, stored under paths relative to a cwd that no longer holds them."""
    recs = []
    for e in range(n):
        ok = e % 2 == 0
        d = run_dir / "artefacts" / "h1" / "put_block" / f"seed0_ep{e}"
        d.mkdir(parents=True)
        Image.new("RGB", (240, 180), MAGENTA).save(d / "points.png")
        arts = {"points_picture": f"gone/outputs/artefacts/h1/put_block/seed0_ep{e}/points.png"}
        if not ok:
            for name, key in (("episode.mp4", "video"), ("episode.rrd", "recording")):
                (d / name).write_bytes(b"x")
                arts[key] = f"gone/outputs/artefacts/h1/put_block/seed0_ep{e}/{name}"
        recs.append({"key": f"k{e}", "config_hash": "h1", "variant": "HiWE", "task": "put_block", "seed": 0,
                     "episode": e, "episode_seed": e, "success": ok, "failed_stage": None if ok else "grasp",
                     "outcome": "success" if ok else "failure", "instruction": f"put the block <{e}>",
                     "failure_reason": "" if ok else "GraspError: all 12 candidates collide",
                     "info": {"plan_text": f"move_to([0.{e}, 0, 0.2])", "pointer_answer": "{block: (1, 2)}"},
                     "artefacts": arts})
    return recs


@pytest.fixture
def run_dir(tmp_path):
    run = tmp_path / "run"
    with ResultStore(run) as st:
        for r in _records(run):
            st.append(r)
    return run


def test_the_page_lists_failures_first_with_their_artefacts(run_dir):
    page = write_html(run_dir, run_dir / "report", max_embedded=2).read_text()
    cards = re.findall(r'<div class="ep (ok|fail)" id="(k\d)">', page)
    assert [c for c, _ in cards] == ["fail"] * 3 + ["ok"] * 3
    assert [k for _, k in cards] == ["k1", "k3", "k5", "k0", "k2", "k4"]
    assert "50.00" in page and "GraspError: all 12 candidates collide" in page  # the success table, the reason
    assert "put the block &lt;1&gt;" in page and "<1>" not in page  # text is escaped
    assert page.count("data:image/png;base64,") == 2  # the first two pictures embedded, the rest linked
    links = re.findall(r'(?:href|src)="(\.\./artefacts/[^"]+)"', page)
    assert len(links) == 3 * 2 + 4 and all((run_dir / "report" / p).resolve().is_file() for p in links)
    assert locate("nowhere/x.png", run_dir) is None


def test_hiwe_report_writes_the_page_and_a_headless_browser_shows_tables_and_pictures(run_dir, tmp_path):
    files = render(run_dir)
    assert HTML_FILE in files and files[HTML_FILE].parent == run_dir / "report"
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium here (make install installs Debian's chromium)")
    shot = tmp_path / "shot.png"
    subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                    f"--screenshot={shot}", "--window-size=1280,2400", files[HTML_FILE].as_uri()],
                   check=True, capture_output=True, timeout=120)
    px = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert px.shape[:2] == (2400, 1280)
    header = (np.abs(px - 238).sum(axis=2) == 0).sum()  # the tables' header cells (#eee)
    magenta = (np.abs(px - np.array(MAGENTA)).sum(axis=2) < 30)
    assert header > 2000, header
    rows = np.flatnonzero(magenta.sum(axis=1) > 150)  # the episodes' pictures, drawn at their size
    assert len(rows) >= 170, len(rows)
