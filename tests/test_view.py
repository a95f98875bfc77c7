"""drystack view (issue 44): one self-contained page, opened offline in headless Chromium, which
the test drives over the DevTools protocol (tests/cdp.py) as a user would: it drags the slider's
thumb and presses keys on it; the screenshots at the first and the last placement differ and are
not blank, and the information panel names each step's stone."""

import io
import shutil
from pathlib import Path

import numpy as np
import pytest
from cdp import CDPError, Chromium
from PIL import Image

from drystack.cli import main
from drystack.errors import DrystackError
from drystack.plan import load_plan

ROOT = Path(__file__).resolve().parents[1]
DEMO_WALL = ROOT / "results/wall-variants-runs/mason/shale24-seed3-62b43ba79d/plan.json"
SIZE = (900, 600)
KEYS = {"Home": 36, "End": 35, "ArrowLeft": 37, "ArrowRight": 39}
SHOWN = """(() => {
  const cell = document.querySelector("#info tr td:nth-child(2)");
  return { value: Number(document.getElementById("slider").value), status: document.getElementById("status").textContent,
           hash: location.hash, stone: cell ? cell.textContent : null,
           error: document.getElementById("error").textContent };
})()"""
"""What the page shows: the slider's value, the status line, the URL's fragment, the panel's
first value (the step's stone) and any start-up error."""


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


def rgb(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def drag_thumb(browser: Chromium, frm: int, to: int, n: int) -> None:
    """Press the mouse on the slider's thumb at value ``frm`` (of ``0..n``), drag it to ``to``
    in a few moves (each one an "input" event and a render) and release it."""
    left, width, y = browser.evaluate(
        "(() => { const r = document.getElementById('slider').getBoundingClientRect(); return [r.left, r.width, r.top + r.height / 2]; })()"
    )
    thumb = 16  # Chromium's default thumb, px: its centre runs from left + 8 to right - 8

    def x(v: float) -> float:
        return left + thumb / 2 + v / n * (width - thumb)

    def mouse(kind: str, v: float, buttons: int) -> None:
        browser.send(
            "Input.dispatchMouseEvent",
            type=kind,
            x=x(v),
            y=y,
            button="left",
            buttons=buttons,
            clickCount=0 if kind == "mouseMoved" else 1,
        )

    mouse("mouseMoved", frm, 0)
    mouse("mousePressed", frm, 1)
    for k in range(1, 5):
        mouse("mouseMoved", frm + (to - frm) * k / 4, 1)
    mouse("mouseReleased", to, 0)


def press(browser: Chromium, key: str) -> None:
    """A key press on the focused element."""
    for kind in ("keyDown", "keyUp"):
        browser.send(
            "Input.dispatchKeyEvent", type=kind, key=key, code=key, windowsVirtualKeyCode=KEYS[key]
        )


def test_the_page_is_self_contained_and_small(page):
    text = page.read_text(encoding="utf-8")
    assert page.stat().st_size < 5e6
    assert "<script src" not in text and "<link" not in text and "import(" in text
    assert "The MIT License" in text and "three.js authors" in text  # three's licence, kept


def test_headless_chromium_draws_the_first_and_the_last_placement_as_the_slider_moves(
    page, tmp_path
):
    stones = [step.stone for step in load_plan(DEMO_WALL).steps]
    n = len(stones)
    try:
        with Chromium(chromium(), tmp_path / "profile", SIZE) as browser:
            browser.send(
                "Emulation.setDeviceMetricsOverride",
                width=SIZE[0],
                height=SIZE[1],
                deviceScaleFactor=1,
                mobile=False,
            )
            browser.send("Page.enable")
            browser.send("Page.navigate", url=page.as_uri())
            browser.wait_for(
                "document.body?.dataset.ready === '1' || document.getElementById('error')?.textContent",
                "the viewer to start",
            )
            shown = browser.evaluate(SHOWN)
            assert not shown["error"], shown["error"]
            # no fragment: the whole structure
            assert (shown["value"], shown["stone"]) == (n, stones[-1])

            drag_thumb(browser, n, 1, n)
            shown = browser.evaluate(SHOWN)
            assert shown == {
                "value": 1,
                "status": f"step 1 of {n}",
                "hash": "#step=1",
                "stone": stones[0],
                "error": "",
            }
            first = rgb(browser.screenshot())

            press(browser, "End")  # the slider kept the focus from the drag
            shown = browser.evaluate(SHOWN)
            assert (shown["value"], shown["hash"], shown["stone"]) == (n, f"#step={n}", stones[-1])
            last = rgb(browser.screenshot())

            press(browser, "Home")
            assert browser.evaluate(SHOWN)["stone"] == "the bare ground: move the slider"
            press(browser, "ArrowRight")  # one step, not two (the page's own key handler too)
            assert browser.evaluate(SHOWN)["stone"] == stones[0]

            # a link to a step still opens it
            browser.send("Page.navigate", url=f"{page.as_uri()}#step=3")
            shown = browser.wait_for(
                f"document.getElementById('slider').value === '3' && {SHOWN}", "#step=3 to be shown"
            )
            assert (shown["value"], shown["stone"]) == (3, stones[2])
    except CDPError as e:
        pytest.fail(f"driving headless Chromium: {e}")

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
