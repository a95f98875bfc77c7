"""drystack view (issue 44): one self-contained page, opened offline in headless Chromium; the
screenshots at the first and the last placement differ and are not blank."""

import io
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from drystack.cli import main
from drystack.errors import DrystackError
from drystack.plan import load_plan

ROOT = Path(__file__).resolve().parents[1]
DEMO_WALL = ROOT / "results/wall-variants-runs/mason/shale24-seed3-62b43ba79d/plan.json"
SIZE = (900, 600)


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    out = tmp_path_factory.mktemp("view") / "wall.html"
    assert main(["view", str(DEMO_WALL), "--out", str(out), "--title", "demo wall"]) == 0
    return out


def chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        pytest.skip("no chromium on PATH (scripts/system-deps.sh installs it)")
    return path


def screenshot(page: Path, fragment: str, tmp_path: Path) -> np.ndarray:
    """The page at ``#fragment`` as Chromium renders it headless (WebGL in software), RGB."""
    shot = tmp_path / f"{fragment.replace('=', '-')}.png"
    subprocess.run(
        [
            chromium(),
            "--headless=new",
            "--no-sandbox",  # the tests run as root
            "--disable-gpu",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--no-first-run",
            "--disable-extensions",
            "--hide-scrollbars",
            f"--user-data-dir={tmp_path / 'profile'}",
            f"--window-size={SIZE[0]},{SIZE[1]}",
            "--virtual-time-budget=15000",  # lets the page unpack and draw before the shot
            f"--screenshot={shot}",
            f"{page.as_uri()}#{fragment}",
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    return np.asarray(Image.open(io.BytesIO(shot.read_bytes())).convert("RGB"), dtype=np.int16)


def test_the_page_is_self_contained_and_small(page):
    text = page.read_text(encoding="utf-8")
    assert page.stat().st_size < 5e6
    assert "<script src" not in text and "<link" not in text and "import(" in text
    assert "The MIT License" in text and "three.js authors" in text  # three's licence, kept


def test_headless_chromium_draws_the_first_and_the_last_placement(page, tmp_path):
    n = len(load_plan(DEMO_WALL).steps)
    first = screenshot(page, "step=1", tmp_path)
    last = screenshot(page, f"step={n}", tmp_path)
    assert first.shape == last.shape == (SIZE[1], SIZE[0], 3)
    # the 3-D view, right of and below the information panel, above the slider bar
    view = (slice(220, SIZE[1] - 80), slice(300, SIZE[0]))
    for shot in (first, last):
        assert shot[view].std() > 10, "a blank view"
        assert len(np.unique(shot[view].reshape(-1, 3), axis=0)) > 200  # shaded stones
    changed = np.abs(first[view] - last[view]).max(axis=2) > 40
    assert changed.mean() > 0.05, "the view did not change between the first and last step"

    # stones in course colours appear: the demo wall's second course is green, its first is not
    def green(shot):
        r, g, b = (shot[view][..., c] for c in range(3))
        return ((g > r + 10) & (g > b + 10)).mean()

    assert green(last) > 0.03 and green(first) < 0.001


def test_view_without_three_says_how_to_get_it(monkeypatch, tmp_path):
    import drystack.view as view

    monkeypatch.setattr(view, "THREE_FILES", (*view.THREE_FILES, "missing.js"))
    with pytest.raises(DrystackError, match="run make setup"):
        view.write_page(load_plan(DEMO_WALL), tmp_path / "x.html")
