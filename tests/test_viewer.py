"""The interactive HTML viewer: its data, its command, and the page in a real (headless) browser."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from posehmm.errors import InvalidValueError, ShapeError
from posehmm.viz.viewer import Panel, Trace, viewer_html, write_viewer

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def _payload(html: str) -> dict:
    m = re.search(r'<script id="posehmm-data" type="application/json">(.*?)</script>', html, re.S)
    assert m, "the page holds its data in one JSON script element"
    return json.loads(m.group(1))


def _walker(t=50, j=4):
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(t, j, 3))
    pos[..., 1] += np.arange(j)                      # a vertical chain
    return pos, np.array([-1, 0, 1, 2][:j])


def test_page_carries_the_data_and_decimates_for_display_only():
    pos, parents = _walker(t=5000)
    pos[3, 2] = np.nan                                # an occluded point stays missing
    trace = Trace("knee", [("motion", np.sin(np.arange(5000) / 50), "#000")], shade=(0, 2999))
    html = viewer_html([Panel("walk </script><b>", pos, parents, 120.0, traces=[trace]),
                        Panel("short", pos[:60], parents, 30.0, highlight=np.array([0, 0, 1, 1], bool),
                              ghost=pos[:60] + 1)], max_frames=2000, title="a & b")
    assert "<title>a &amp; b</title>" in html
    assert html.count("</script>") == 2               # the title cannot close the data element
    data = _payload(html)
    first, second = data["panels"]
    assert first["stride"] == 3 and first["frames"] == 1667 and first["source_frames"] == 5000
    assert first["fps"] == 40.0 and second["fps"] == 30.0 and data["fps"] == 40.0
    flat = np.array([np.nan if v is None else v for v in first["positions"]]).reshape(1667, 4, 3)
    np.testing.assert_allclose(flat[1], pos[3], rtol=1e-4, atol=1e-4)      # frame 3 kept, its NaN as null
    assert np.isnan(flat[1, 2]).all()
    np.testing.assert_allclose(flat[10], pos[30], rtol=1e-4, atol=1e-4)
    assert first["traces"][0]["shade"] == [0, 999] and len(first["traces"][0]["series"][0]["values"]) == 1667
    assert second["highlight"] == [False, False, True, True] and second["parents"] == [-1, 0, 1, 2]
    ghost = np.array([np.nan if v is None else v for v in second["ghost"]]).reshape(60, 4, 3)
    np.testing.assert_allclose(ghost, pos[:60] + 1, atol=1e-3)          # NaN where the positions are


def test_bad_panels_are_refused_by_name(tmp_path):
    pos, parents = _walker()
    with pytest.raises(ShapeError, match=r"panel 0 \('x'\): positions must have shape"):
        viewer_html([Panel("x", pos[..., :2], parents, 30.0)])
    with pytest.raises(ShapeError, match="parents"):
        viewer_html([Panel("x", pos, parents[:2], 30.0)])
    with pytest.raises(ShapeError, match="trace 'k'"):
        viewer_html([Panel("x", pos, parents, 30.0, traces=[Trace("k", [("m", np.zeros(3), "#000")])])])
    with pytest.raises(InvalidValueError, match="at least one panel"):
        viewer_html([])
    with pytest.raises(InvalidValueError, match=r"\.html"):
        write_viewer([Panel("x", pos, parents, 30.0)], tmp_path / "page.png")


@pytest.mark.slow
def test_view_command_files_samples_reconstructions(tmp_path, capsys, data_root):
    from posehmm.cli.main import main

    amc = Path(data_root) / "cmu_mocap" / "asf_amc"
    model = tmp_path / "walk.npz"
    assert main(["fit", str(amc / "35_01.amc"), str(amc / "35_02.amc"), "--states", "3", "--out", str(model),
                 "--quiet"]) == 0
    page = tmp_path / "page.html"
    assert main(["view", str(amc / "35_03.amc"), str(model), "--num", "2", "--frames", "40", "--out", str(page),
                 "--quiet"]) == 0
    data = _payload(page.read_text())
    assert [p["title"] for p in data["panels"]] == ["real: 35_03.amc", "hhmm-m sample 1 (walk.npz)",
                                                    "hhmm-m sample 2 (walk.npz)"]
    assert data["panels"][1]["frames"] == 40 and "mocap.cs.cmu.edu" in data["acknowledgement"]
    capsys.readouterr()
    rec = tmp_path / "rec.html"
    assert main(["view", str(model), str(amc / "35_03.amc"), "--hide", "left_leg", "--out", str(rec), "--quiet"]) == 0
    panel = _payload(rec.read_text())["panels"][0]
    assert panel["title"].startswith("hhmm-m reconstruction of left_leg")
    assert panel["ghost"] is not None and any(panel["highlight"]) and not all(panel["highlight"])
    assert panel["traces"] and all(t["name"].startswith(("lfemur", "ltibia", "lfoot", "ltoes")) for t in panel["traces"])
    imputed = panel["traces"][0]["series"][1]["values"]
    lo, hi = panel["traces"][0]["shade"]
    assert all(v is None for v in imputed[hi + 1:]) and all(v is not None for v in imputed[lo:hi + 1])
    # user errors: one line, exit 2, nothing written over
    before = page.read_bytes()
    assert main(["view", str(amc / "35_03.amc"), "--out", str(page)]) == 2
    assert "exists" in capsys.readouterr().err and page.read_bytes() == before
    assert main(["view", str(amc / "35_03.amc"), "--hide", "left_leg", "--out", str(tmp_path / "x.html")]) == 2
    assert "--hide needs exactly one model" in capsys.readouterr().err
    assert main(["view", str(amc / "35_03.amc"), "--out", str(amc / "35_03.amc")]) == 2
    capsys.readouterr()
    assert main(["view", str(page), "--out", str(page), "--force"]) == 2     # an input is never an output
    assert "is one of the inputs" in capsys.readouterr().err and page.read_bytes() == before


def _browser():
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def _run_browser(browser, args, timeout=120):
    base = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run",
            "--window-size=1100,900", "--virtual-time-budget=3000"]
    return subprocess.run(base + args, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_page_renders_in_a_headless_browser(tmp_path):
    browser = _browser()
    if browser is None:
        pytest.skip("no Chromium/Chrome on PATH (.ci/run installs Debian's chromium); the browser test needs one")
    pos, parents = _walker(t=120)
    t = np.arange(120)
    pos[:, :, 0] += np.sin(t / 10)[:, None] * np.arange(4)[None]      # a moving chain
    occluded = np.repeat(pos[:1], 240, 0) + 1500.0        # at 60 fps, far from the origin, root hidden at times
    occluded[5:15, 0] = np.nan
    page = write_viewer([Panel("moving <!--<script> </script>", pos, parents, 30.0,
                               traces=[Trace("x", [("motion", pos[:, 3, 0], "#1f4e8c")])]),
                         Panel("still, 60 fps", occluded, parents, 60.0)], tmp_path / "page.html")
    url = page.resolve().as_uri()
    dom = _run_browser(browser, ["--dump-dom", url + "#frame=5"])
    m = re.search(r'<div id="status" data-state="(\w+)"[^>]*>(.*?)</div>', dom.stdout, re.S)
    assert m, f"the page did not report its state; browser stderr: {dom.stderr[-500:]}"
    status = json.loads(m.group(2))
    assert m.group(1) == "ready" and status["errors"] == [] and status["frame"] == 5, status
    assert "moving &lt;!--&lt;script&gt; &lt;/script&gt;" in dom.stdout       # the title shown as text
    shots = []
    for frame in (5, 60):
        out = tmp_path / f"frame{frame}.png"
        _run_browser(browser, [f"--screenshot={out}", url + f"#frame={frame}"])
        assert out.exists() and out.stat().st_size > 1000, f"no screenshot of frame {frame}"
        import matplotlib.image as mpimg

        shots.append(mpimg.imread(out))
    assert shots[0].shape == shots[1].shape
    changed = np.mean(np.any(np.abs(shots[0] - shots[1]) > 0.05, axis=-1))
    assert changed > 0.001, f"frames 5 and 60 look the same ({changed:.5f} of the pixels differ)"


@pytest.mark.slow
def test_demo_writes_a_viewer_of_its_samples(tmp_path, capsys):
    from posehmm.cli.main import main

    page = tmp_path / "demo.html"
    assert main(["demo", "--no-animation", "--view", str(page), "--quiet"]) == 0
    data = _payload(page.read_text())
    assert [p["title"] for p in data["panels"]] == ["HHMM-M sample 1", "HHMM-M sample 2", "HHMM-M sample 3",
                                                    "held-out synthetic clip (subject 4)"]
    assert data["panels"][0]["fps"] == 30.0 and data["panels"][3]["fps"] == 120.0 and data["fps"] == 120.0
    assert main(["demo", "--no-animation", "--open"]) == 2
    assert "--open: only with --view" in capsys.readouterr().err
