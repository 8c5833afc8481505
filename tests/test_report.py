"""`dexterity report`: a results folder's page, that a browser opens from the disk.

The page is checked as HTML here (every link relative and resolving, nothing fetched from
elsewhere, the tables and media in place) and, in the slow suite, in a real browser: headless
Chromium from the distribution (scripts/install-system-deps.sh installs it) takes a screenshot
and dumps the DOM after the page's script has marked each video and image as loaded or not.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.report import REPORT_NAME, write_report

RESULTS = Path(__file__).resolve().parents[1] / "results"
DEMONSTRATION = RESULTS / "ablation-egg" / "EggHandOver-v0_quick_seed0.npz"
CHROMIUM = "/usr/bin/chromium"
METHODS = ("TOPDM <quick>", "MPPI & friends")


class Page(HTMLParser):
    """The page's elements as (tag, attributes) and the text of each table cell."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.elements: list[tuple[str, dict[str, str]]] = []
        self.cells: list[str] = []
        self._cell: list[str] | None = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        self.elements.append((tag, {k: v or "" for k, v in attrs}))
        if tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.cells.append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)

    def all(self, tag: str) -> list[dict[str, str]]:
        return [attrs for t, attrs in self.elements if t == tag]


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    """A results folder with a summary, a nested summary, a demonstration, a figure, videos."""
    import imageio.v3 as iio

    from dexterity.video import write_video

    folder = tmp_path_factory.mktemp("results") / "my run"  # a space, to be escaped in the links
    (folder / "sub").mkdir(parents=True)
    summary = {
        "experiment": "two methods on one task",
        "machine": {"platform": "a test machine", "cpu_count": 3},
        "versions": {"mujoco": "9.9.9"},
        "rows": [
            {"method": METHODS[0], "success_rate": 1.0, "mean_return": 25.7},
            {"method": METHODS[1], "success_rate": 0.0, "mean_return": float("nan")},
        ],
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    (folder / "sub" / "summary.json").write_text(json.dumps([{"seed": 0, "best": 40.5}, {"seed": 1, "best": 38}]))
    (folder / "damaged.json").write_text("{not json")
    shutil.copy(DEMONSTRATION, folder / "sub" / DEMONSTRATION.name)
    frames = [np.full((48, 64, 3), 30 * i, dtype=np.uint8) for i in range(8)]
    iio.imwrite(folder / "figure.png", frames[4])
    write_video(frames, folder / "clip.mp4")
    write_video(frames, folder / "sub" / "clip.gif")
    (folder / "broken.mp4").write_bytes(b"this is not a video")
    (folder / "sub" / "learning curve.csv").write_text("step,return\n0,1\n")
    return folder


def local_links(page: Page) -> list[str]:
    links = [a.get("src") or a.get("href") for tag, a in page.elements if tag in ("img", "video", "a", "source")]
    return [link for link in links if link and not link.startswith("#")]


def test_every_link_is_relative_and_resolves_and_nothing_comes_from_elsewhere(results, tmp_path):
    for page_path in (write_report(results), write_report(results, tmp_path / "elsewhere" / "page.html")):
        text = page_path.read_text()
        page = Page(text)
        links = local_links(page)
        assert len(links) >= 8
        for link in links:
            parsed = urlparse(link)
            assert not parsed.scheme and not parsed.netloc and not link.startswith("/"), link
            assert (page_path.parent / unquote(link)).is_file(), f"{link} does not resolve from {page_path}"
        assert not page.all("link") and all("src" not in s for s in page.all("script"))  # all inline
        assert "http://" not in text and "https://" not in text
        assert str(results) not in text  # no absolute path of this machine


def test_the_page_shows_the_tables_the_demonstrations_the_figures_and_the_videos(results):
    page = Page(write_report(results).read_text())
    assert (results / REPORT_NAME).is_file()
    assert set(METHODS) <= set(page.cells)  # the summary's rows, escaped and back
    assert "<quick>" not in (results / REPORT_NAME).read_text()  # escaped in the HTML
    assert {"seed", "best", "40.5"} <= set(page.cells)  # the nested summary's records
    assert {"EggHandOver-v0", "quick", "yes"} <= set(page.cells)  # the demonstration, solved
    assert {"a test machine", "9.9.9"} <= set(page.cells)  # where the results were made
    assert [v["src"] for v in page.all("video")] == ["broken.mp4", "clip.mp4"]
    assert {i["src"] for i in page.all("img")} == {"figure.png", "sub/clip.gif"}
    assert "damaged.json cannot be read as JSON" in (results / REPORT_NAME).read_text()


def test_a_missing_folder_is_a_clear_error(tmp_path):
    with pytest.raises(NotADirectoryError, match="no results folder at"):
        write_report(tmp_path / "nothing here")


def chromium(*args: str, tmp_path: Path) -> subprocess.CompletedProcess:
    command = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        f"--user-data-dir={tmp_path / 'profile'}", *args,
    ]  # fmt: skip
    return subprocess.run(command, capture_output=True, text=True, timeout=120, check=True)


@pytest.mark.slow
def test_a_headless_browser_renders_the_table_and_plays_the_videos(results, tmp_path):
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"no headless browser at {CHROMIUM}: run scripts/install-system-deps.sh (chromium)")
    import imageio.v3 as iio

    url = write_report(results).as_uri()
    screenshot = tmp_path / "page.png"
    chromium(f"--screenshot={screenshot}", "--window-size=1200,900", url, tmp_path=tmp_path)
    image = iio.imread(screenshot)
    assert image.shape[:2] == (900, 1200)
    dark = (image[..., :3].max(axis=-1) < 100).mean()  # text and table lines on a white page
    assert 0.002 < dark < 0.5

    # the DOM once the videos had (virtual) time to load and the page's script marked them
    dom = Page(chromium("--virtual-time-budget=10000", "--dump-dom", url, tmp_path=tmp_path).stdout)
    assert set(METHODS) <= set(dom.cells) and len(dom.all("table")) >= 4
    states = {v["src"]: v.get("data-state") for v in dom.all("video")}
    assert states == {"clip.mp4": "loaded", "broken.mp4": "error"}  # so a video that fails shows
    assert {i["src"]: i.get("data-state") for i in dom.all("img")} == {"figure.png": "loaded", "sub/clip.gif": "loaded"}
