"""A static HTML page of a results folder: its tables, figures, videos, configurations and machine.

:func:`write_report` reads what a results folder holds (``dexterity plan``, ``dexterity
experiment`` and the scripts write them) and writes one page, ``index.html`` by default, that a
browser opens from the disk without a server: every figure, video and file is linked by a
relative path, the style sheet and the one small script are inline, and nothing is fetched from
anywhere else. So the folder can be copied, zipped or served as it is.

=================== ==========================================================================
found in the folder on the page
=================== ==========================================================================
``*.json``          a section each: lists of records and tables of tables as tables, the rest
                    as nested key-value tables; ``machine`` and ``versions`` also under Machine
``*.npz``           demonstrations: one row each (task, method, seed, steps, return, success,
                    simulated steps, planning time), their configurations and library versions
``*.png``, ...      figures, shown
``*.mp4``, ...      videos, played in place (``<video>``); GIFs as images
``*.csv``, ...      listed with links
=================== ==========================================================================

The script marks every video and image with ``data-state="loaded"`` once the browser has decoded
it, or ``"error"`` (and says so under it) where it cannot, which is how the browser test checks
that the videos play.
"""

from __future__ import annotations

import datetime
import html
import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

from dexterity.provenance import library_versions, machine

__all__ = ["REPORT_NAME", "Contents", "collect", "render_report", "write_report"]

REPORT_NAME = "index.html"
FIGURE_SUFFIXES = (".png", ".jpg", ".jpeg", ".svg")
VIDEO_SUFFIXES = (".mp4", ".webm")
ANIMATION_SUFFIXES = (".gif",)
FILE_SUFFIXES = (".csv", ".txt", ".log", ".md", ".yaml", ".yml", ".toml", ".pt")
PROVENANCE_KEYS = ("machine", "versions")
_MAX_FILES = 2000  # a folder of more is not a results folder; the page would not be read either


@dataclass
class Contents:
    """What a results folder holds, each path relative to the folder, in a stable order."""

    folder: Path
    json_files: list[Path] = field(default_factory=list)
    demonstrations: list[Path] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    videos: list[Path] = field(default_factory=list)
    animations: list[Path] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)


def collect(folder: str | os.PathLike) -> Contents:
    """The files of ``folder`` (and its subfolders) that the page shows, by kind."""
    folder = Path(folder)
    if not folder.is_dir():
        raise NotADirectoryError(f"no results folder at {folder}")
    contents = Contents(folder)
    paths = sorted(p for p in folder.rglob("*") if p.is_file() and not p.name.startswith("."))
    if len(paths) > _MAX_FILES:
        raise ValueError(f"{folder} holds {len(paths)} files; a results folder holds at most {_MAX_FILES}")
    kinds = (
        ((".json",), contents.json_files),
        ((".npz",), contents.demonstrations),
        (FIGURE_SUFFIXES, contents.figures),
        (VIDEO_SUFFIXES, contents.videos),
        (ANIMATION_SUFFIXES, contents.animations),
        (FILE_SUFFIXES, contents.files),
    )
    for path in paths:
        for suffixes, found in kinds:
            if path.suffix.lower() in suffixes and path.name != REPORT_NAME:
                found.append(path.relative_to(folder))
                break
    return contents


def write_report(folder: str | os.PathLike, output: str | os.PathLike | None = None) -> Path:
    """Write the page of ``folder`` to ``output`` (default ``folder/index.html``); returns its path."""
    folder = Path(folder)
    output = folder / REPORT_NAME if output is None else Path(output)
    page = render_report(collect(folder), output.parent)
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(page, encoding="utf-8")
    return output


def render_report(contents: Contents, page_folder: str | os.PathLike) -> str:
    """The page's HTML, its links relative to ``page_folder`` (where the page will be written)."""
    page_folder = Path(page_folder)

    def link(relative: Path) -> str:
        return quote(Path(os.path.relpath((contents.folder / relative).resolve(), page_folder.resolve())).as_posix())

    title = contents.folder.resolve().name
    summaries = {path: _read_json(contents.folder / path) for path in contents.json_files}
    sections = [
        _videos_section(contents, link),
        *(_json_section(path, value, link(path)) for path, value in summaries.items()),
        _figures_section(contents, link),
        _demonstrations_section(contents, link),
        _files_section(contents, link),
        _machine_section(summaries),
    ]
    sections = [s for s in sections if s]
    nav = "".join(f'<li><a href="#{s.anchor}">{_e(s.title)}</a></li>' for s in sections)
    body = "\n".join(s.html for s in sections) or "<p>This folder holds nothing the page can show.</p>"
    written = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return _PAGE.format(
        title=_e(title),
        nav=nav,
        body=body,
        written=_e(written),
        version=_e(library_versions().get("dexterity", "?")),
        style=" ".join(_STYLE.split()),  # one line each: the page is read by browsers, this module by people
        script=" ".join(_SCRIPT.split()),
    )


# ---------------------------------------------------------------------------- sections
@dataclass
class _Section:
    anchor: str
    title: str
    html: str


def _section(anchor: str, title: str, inner: str) -> _Section:
    return _Section(anchor, title, f'<section id="{_e(anchor)}"><h2>{_e(title)}</h2>\n{inner}\n</section>')


def _anchor(path: Path) -> str:
    return "json-" + "".join(c if c.isalnum() else "-" for c in path.as_posix())


def _json_section(path: Path, value: object, href: str) -> _Section:
    if isinstance(value, _Unreadable):
        return _section(_anchor(path), path.as_posix(), f'<p class="error">{_e(value.reason)}</p>')
    heading = f'<p class="source">from <a href="{_e(href)}">{_e(path.as_posix())}</a></p>'
    if isinstance(value, dict) and not _is_table_of_tables(value):
        # its scalars in one table, then each table or nested entry under its own heading
        title = value.get("experiment") if isinstance(value.get("experiment"), str) else None
        shown = {k: v for k, v in value.items() if k not in PROVENANCE_KEYS and k != "experiment"}
        scalars = {k: v for k, v in shown.items() if _is_scalar(v) or _short_list(v)}
        inner = (f"<p>{_e(title)}</p>" if title else "") + (_value_html(scalars, depth=0) if scalars else "")
        for key, item in shown.items():
            if key not in scalars:
                inner += f"<h3>{_e(str(key))}</h3>{_value_html(item, depth=1)}"
    else:
        inner = _value_html(value, depth=0)
    return _section(_anchor(path), path.as_posix(), heading + inner)


def _demonstrations_section(contents: Contents, link) -> _Section | None:
    if not contents.demonstrations:
        return None
    from dexterity.data.demonstration import load_demonstration

    header = ["task", "method", "seed", "steps", "return", "solved", "simulated steps", "planning s", "file"]
    rows, configs, versions, problems = [], {}, {}, []
    for path in contents.demonstrations:
        try:
            demo = load_demonstration(contents.folder / path)
        except (ValueError, OSError) as error:  # not a demonstration, or a damaged one: said, not fatal
            problems.append(f"{path.as_posix()}: {error}")
            continue
        name = str(demo.config.get("name", "custom"))
        configs.setdefault(name, demo.config)
        versions.setdefault(json.dumps(demo.versions, sort_keys=True), demo.versions)
        finished = demo.steps >= int(demo.config.get("episode_steps", demo.steps) or demo.steps)
        rows.append(
            [
                _e(demo.env_id),
                _e(name),
                str(demo.seed),
                str(demo.steps) + ("" if finished else " (unfinished)"),
                _number(sum(demo.rewards)),
                "yes" if demo.solved else "no",
                _number(sum(demo.plan_sim_steps)),
                _number(sum(demo.plan_seconds)),
                f'<a href="{_e(link(path))}">{_e(path.as_posix())}</a>',
            ]
        )
    inner = _table(header, rows)
    if configs:
        items = "".join(
            f"<details><summary>{_e(name)}</summary>{_value_html(config, depth=1)}</details>"
            for name, config in configs.items()
        )
        inner += f"<h3>Configurations</h3>{items}"
    if versions:
        inner += "<h3>Library versions</h3>" + "".join(_value_html(v, depth=1) for v in versions.values())
    if problems:
        inner += '<ul class="error">' + "".join(f"<li>{_e(p)}</li>" for p in problems) + "</ul>"
    return _section("demonstrations", "Demonstrations", inner)


def _figures_section(contents: Contents, link) -> _Section | None:
    if not contents.figures:
        return None
    items = "".join(
        f'<figure><img src="{_e(link(p))}" alt="{_e(p.as_posix())}" loading="eager">'
        f'<figcaption>{_e(p.as_posix())} <span class="status"></span></figcaption></figure>'
        for p in contents.figures
    )
    return _section("figures", "Figures", f'<div class="gallery">{items}</div>')


def _videos_section(contents: Contents, link) -> _Section | None:
    if not (contents.videos or contents.animations):
        return None
    items = [
        f'<figure><video src="{_e(link(p))}" controls loop muted playsinline preload="auto"></video>'
        f'<figcaption><a href="{_e(link(p))}">{_e(p.as_posix())}</a> <span class="status"></span></figcaption>'
        "</figure>"
        for p in contents.videos
    ]
    items += [
        f'<figure><img src="{_e(link(p))}" alt="{_e(p.as_posix())}" loading="eager">'
        f'<figcaption>{_e(p.as_posix())} <span class="status"></span></figcaption></figure>'
        for p in contents.animations
    ]
    return _section("videos", "Videos", f'<div class="gallery">{"".join(items)}</div>')


def _files_section(contents: Contents, link) -> _Section | None:
    if not contents.files:
        return None
    items = "".join(f'<li><a href="{_e(link(p))}">{_e(p.as_posix())}</a></li>' for p in contents.files)
    return _section("files", "Other files", f"<ul>{items}</ul>")


def _machine_section(summaries: dict[Path, object]) -> _Section:
    recorded: dict[str, tuple[list[str], dict]] = {}
    for path, value in summaries.items():
        if isinstance(value, dict):
            for key in PROVENANCE_KEYS:
                if isinstance(value.get(key), dict):
                    entry = recorded.setdefault(json.dumps([key, value[key]], sort_keys=True), ([], value[key]))
                    entry[0].append(f"{key} in {path.as_posix()}")
    inner = "".join(
        f"<h3>{_e(', '.join(where))}</h3>{_value_html(value, depth=1)}" for where, value in recorded.values()
    )
    here = {"machine": machine(), "versions": library_versions()}
    inner += f"<h3>This page was written on</h3>{_value_html(here, depth=1)}"
    return _section("machine", "Machine", inner)


# ---------------------------------------------------------------------------- JSON as HTML
class _Unreadable:
    def __init__(self, reason: str) -> None:
        self.reason = reason


def _read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        return _Unreadable(f"{path.name} cannot be read as JSON: {error}")


def _is_scalar(value: object) -> bool:
    return value is None or isinstance(value, str | int | float | bool)


def _is_record(value: object) -> bool:
    return isinstance(value, dict) and bool(value) and all(_is_scalar(v) or _short_list(v) for v in value.values())


def _short_list(value: object) -> bool:
    return isinstance(value, list) and len(value) <= 8 and all(_is_scalar(v) for v in value)


def _is_table_of_tables(value: dict) -> bool:
    return len(value) > 1 and all(_is_record(v) for v in value.values())


def _columns(records: Iterable[dict]) -> list[str]:
    columns: list[str] = []
    for record in records:
        columns += [k for k in record if k not in columns]
    return columns


def _value_html(value: object, depth: int) -> str:
    """Records as tables, a table of tables as one table, anything else as key-value tables."""
    if _is_scalar(value) or _short_list(value):
        return _cell(value)
    if isinstance(value, list):
        if value and all(_is_record(v) for v in value):
            columns = _columns(value)
            return _table(columns, [[_cell(r.get(c, "")) for c in columns] for r in value])
        items = "".join(f"<li>{_value_html(v, depth + 1)}</li>" for v in value)
        return _collapsed(f"{len(value)} items", f"<ol>{items}</ol>", depth)
    assert isinstance(value, dict)
    if _is_table_of_tables(value):
        columns = _columns(value.values())
        rows = [[_e(str(k)), *(_cell(v.get(c, "")) for c in columns)] for k, v in value.items()]
        return _table(["", *columns], rows)
    rows = []
    for key, item in value.items():
        inner = _value_html(item, depth + 1)
        if not (_is_scalar(item) or _short_list(item)) and depth >= 1:
            inner = _collapsed(f"{len(item)} entries", inner, depth)
        rows.append(f"<tr><th>{_e(str(key))}</th><td>{inner}</td></tr>")
    return f'<table class="kv">{"".join(rows)}</table>'


def _collapsed(summary: str, inner: str, depth: int) -> str:
    return inner if depth == 0 else f"<details><summary>{_e(summary)}</summary>{inner}</details>"


def _cell(value: object) -> str:
    if isinstance(value, list):
        return ", ".join(_cell(v) for v in value)
    if isinstance(value, bool) or value is None:
        return _e(str(value).lower()) if value is not None else "&ndash;"
    if isinstance(value, int | float):
        return _number(value)
    return _e(str(value))


def _number(value: float) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return "&ndash;"
    if isinstance(value, int) or float(value).is_integer():
        return f"{int(value):,}"
    return f"{value:.6g}" if abs(value) < 1e5 else f"{value:,.0f}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    """A table of the header's (plain) names and rows of cells that are HTML already."""
    head = "".join(f"<th>{_e(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f'<div class="wide"><table class="data"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>'


def _e(text: str) -> str:
    return html.escape(text, quote=True)


# ---------------------------------------------------------------------------- page
_STYLE = """
body { font: 15px/1.45 system-ui, sans-serif; margin: 0 auto; max-width: 1180px; padding: 1em 2em; color: #222; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
nav ul { display: flex; flex-wrap: wrap; gap: 0.4em 1.2em; padding: 0; list-style: none; }
table { border-collapse: collapse; margin: 0.5em 0; }
td, th { border: 1px solid #ddd; padding: 0.25em 0.6em; vertical-align: top; text-align: left; }
table.data td { font-variant-numeric: tabular-nums; } table.data thead th { background: #f0f0f0; }
table.kv > tbody > tr > th, table.kv > tr > th { background: #fafafa; font-weight: 600; }
.wide { overflow-x: auto; } .gallery { display: flex; flex-wrap: wrap; gap: 1em; }
figure { margin: 0; max-width: 100%; } figure img, figure video { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; } .error, .status.error { color: #b00; }
.source, footer { color: #666; font-size: 0.85em; } details { margin: 0.2em 0; } summary { cursor: pointer; }
"""

# marks each video and image with data-state="loaded" or "error"; runs from the disk, no network
_SCRIPT = """
for (const media of document.querySelectorAll("video, figure img")) {
  const status = media.closest("figure").querySelector(".status");
  const mark = (state) => {
    media.dataset.state = state;
    if (state === "error") { status.textContent = "(this browser cannot load it)"; status.classList.add("error"); }
  };
  const ready = media.tagName === "VIDEO" ? media.readyState >= 2 : media.complete && media.naturalWidth > 0;
  if (ready) { mark("loaded"); }
  media.addEventListener(media.tagName === "VIDEO" ? "loadeddata" : "load", () => mark("loaded"));
  media.addEventListener("error", () => mark("error"));
}
"""

_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}: results</title>
<style>{style}</style>
</head>
<body>
<h1>{title}</h1>
<nav><ul>{nav}</ul></nav>
{body}
<footer><p>Written by dexterity {version} (<code>dexterity report</code>) on {written}.</p></footer>
<script>{script}</script>
</body>
</html>
"""
