"""The reproduction report as one self-contained offline HTML page (``reproduction/index.html``).

A leaf: :mod:`cemsim.reproduce` calls it with the block lines its sections return (the same list that becomes
``report.md``), never with the Markdown file read back. The sections write a small, fixed set of blocks, one a line:
headings (``#``, ``##``, ``###``), paragraphs, pipe tables (header row, ``|---|`` row, body rows), a picture alone
on a line (``![alt](file.png)``), bullet items (``- ``), a bold caption (``**name**``) and fenced code; inline they
use ``code``, ``**bold**`` and ``[text](target)``. :func:`report_page_html` renders exactly those, so nothing a
section computes is repeated here and the Markdown and the page cannot disagree.

The page needs no network: the style sheet and the one script are inline, the pictures are inline as base64
``data:`` URIs, and the 3D mode-shape page (meshcat's bundled viewer, itself offline) is carried inside the page,
gzip-compressed and base64-encoded, and shown in an ``<iframe srcdoc>`` when the reader asks for it (a button):
the file stays one file that can be mailed or moved alone, and the page opens at once without running a WebGL
animation while one reads the tables. The 3D page is also linked as the file beside it.

Tables: a column whose header is ``ratio`` (or a cell part named ``ratio`` in a header such as ``cemsim, pred.,
ratio, meas.``) is coloured by how far the ratio is from 1, symmetrically in log (a ratio r and 1/r get the same
colour; :data:`RATIO_BANDS`, shown in the legend); columns of the report's values (headers that begin with
``report`` or a table's name, such as ``report FEM (Hz)`` or ``Table 3.1 predicted``) are shaded; ``NO``, ``FAIL``,
``UNSTABLE`` and failed-requirement cells are marked. Each ``##`` heading opens a ``<section>``, listed in the table
of contents.
"""

from __future__ import annotations

import base64
import gzip
import html
import math
import re
from pathlib import Path

__all__ = ["RATIO_BANDS", "ratio_class", "report_page_html"]

#: (largest factor away from 1, CSS class, colour): a ratio r is in the first band with max(r, 1/r) <= factor.
RATIO_BANDS = ((1.02, "r0", "#7fcf7f"), (1.10, "r1", "#c8e89a"), (1.25, "r2", "#fde58a"), (1.50, "r3", "#fdb46a"),
               (math.inf, "r4", "#f47b6b"))

_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml",
         ".gif": "image/gif", ".webp": "image/webp"}
_NUMBER = re.compile(r"^[-+±]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?( ?%)?$")
_IMAGE_LINE = re.compile(r"^!\[([^\]]*)\]\(([^)\s]+)\)$")
_REPORT_HEADER = re.compile(r"^(report\b|table \d|t\d\.\d+)", re.IGNORECASE)  # a column of the report's values
_BAD = {"NO", "FAIL", "UNSTABLE"}


def ratio_class(text):
    """The CSS class of a ratio cell (:data:`RATIO_BANDS`), or None if ``text`` is not a positive finite number.

    Examples
    --------
    >>> ratio_class("1.015"), ratio_class("0.95"), ratio_class("2.0"), ratio_class("-")
    ('r0', 'r1', 'r4', None)
    """
    try:
        r = float(str(text).strip())
    except ValueError:
        return None
    if not (math.isfinite(r) and r > 0):
        return "r4" if math.isfinite(r) else None
    far = max(r, 1.0 / r)
    for factor, css, _colour in RATIO_BANDS:
        if far <= factor * (1 + 1e-12):
            return css
    return RATIO_BANDS[-1][1]


def _slug(text, taken):
    base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
    slug, n = base, 2
    while slug in taken:
        slug, n = f"{base}-{n}", n + 1
    taken.add(slug)
    return slug


def _inline(text, links):
    """Escape ``text`` and render the sections' inline marks: `code`, **bold**, [text](target)."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if len(part) >= 2 and part.startswith("`") and part.endswith("`"):
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
            continue
        s = html.escape(part, quote=False)
        s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)

        def link(m):
            label, target = m.group(1), html.unescape(m.group(2))
            href = links.get(target, target)
            return f'<a href="{html.escape(href)}">{label}</a>'

        out.append(re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", link, s))
    return "".join(out)


def _cells(row):
    row = row.strip()
    if row.startswith("|"):
        row = row[1:]
    if row.endswith("|"):
        row = row[:-1]
    return [c.strip() for c in row.split("|")]


def _is_separator(row):
    return bool(re.fullmatch(r"\|?(\s*:?-{3,}:?\s*\|)*\s*:?-{3,}:?\s*\|?", row.strip()))


def _ratio_parts(header):
    """Indices of the comma-separated parts of a header cell that are ratios: [None] for a whole-cell ratio."""
    h = header.strip().lower()
    if h == "ratio" or h.endswith(" ratio"):
        return [None]
    tail = h.split(":", 1)[-1]
    parts = [p.strip() for p in tail.split(",")]
    return [i for i, p in enumerate(parts) if p == "ratio"] if len(parts) > 1 else []


def _table_html(rows, links):
    header = _cells(rows[0])
    body = [_cells(r) for r in rows[2:]] if len(rows) > 1 and _is_separator(rows[1]) else [_cells(r) for r in rows[1:]]
    ratio = [_ratio_parts(h) for h in header]
    report_col = [bool(_REPORT_HEADER.search(h)) and not ratio[i] for i, h in enumerate(header)]
    failed_col = ["failed" in h.lower() for h in header]
    out = ['<div class="table"><table>', "<thead><tr>"]
    for i, h in enumerate(header):
        cls = ' class="ref"' if report_col[i] else (' class="ratio"' if ratio[i] else "")
        out.append(f"<th{cls}>{_inline(h, links)}</th>")
    out.append("</tr></thead><tbody>")
    for cells in body:
        out.append("<tr>")
        for i, cell in enumerate(cells):
            classes = []
            content = _inline(cell, links)
            parts = ratio[i] if i < len(ratio) else []
            if parts == [None]:
                css = ratio_class(cell)
                if css:
                    classes.append(css)
            elif parts:  # a cell of comma-separated values, some of them ratios
                pieces = [piece.strip() for piece in cell.split(",")]
                rendered = []
                for k, piece in enumerate(pieces):
                    css = ratio_class(piece) if k in parts else None
                    rendered.append(f'<span class="{css}">{_inline(piece, links)}</span>' if css
                                    else _inline(piece, links))
                content = ", ".join(rendered)
            numeric = _NUMBER.match(cell) or re.fullmatch(r"[-+\d.eE%, /±()\[\]]+", cell)
            if numeric and not (i < len(header) and header[i].lower() == "unit"):
                classes.append("num")
            if i < len(report_col) and report_col[i]:
                classes.append("ref")
            if cell.upper() in _BAD or cell.startswith("UNSTABLE") or (
                    i < len(failed_col) and failed_col[i] and cell not in ("none", "-", "")):
                classes.append("bad")
            if i < len(failed_col) and failed_col[i]:  # long requirement names may break after an underscore
                content = content.replace("_", "_<wbr>")
            cls = f' class="{" ".join(classes)}"' if classes else ""
            out.append(f"<td{cls}>{content}</td>")
        out.append("</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


def _picture_html(alt, target, folder):
    path = Path(folder) / target
    mime = _MIME.get(path.suffix.lower())
    if mime is None or not path.is_file():
        return f'<p class="missing">(picture {html.escape(target)} not found beside the report)</p>'
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure><img src="data:{mime};base64,{data}" alt="{html.escape(alt)}">'
            f"<figcaption>{html.escape(target)}</figcaption></figure>")


def _blocks(lines):
    """The block lines as text lines (a section may hand over several lines in one string)."""
    text = "\n".join(lines)
    return text.split("\n")


def _render_body(lines, folder, links, toc):
    """HTML of the block lines; ``toc`` collects (level, id, title) of the ## and ### headings."""
    out, paragraph, table, items = [], [], [], []
    taken, in_section = set(), False
    rows = _blocks(lines)

    def flush():
        if paragraph:
            out.append(f"<p>{_inline(' '.join(paragraph), links)}</p>")
            paragraph.clear()
        if table:
            out.append(_table_html(list(table), links))
            table.clear()
        if items:
            out.append("<ul>" + "".join(f"<li>{_inline(i, links)}</li>" for i in items) + "</ul>")
            items.clear()

    i = 0
    while i < len(rows):
        line = rows[i]
        stripped = line.strip()
        if stripped.startswith("```"):
            flush()
            j = i + 1
            while j < len(rows) and not rows[j].strip().startswith("```"):
                j += 1
            out.append(f"<pre>{html.escape(chr(10).join(rows[i + 1:j]))}</pre>")
            i = j + 1
            continue
        if stripped.startswith("|"):
            if paragraph or items:
                flush()
            table.append(stripped)
            i += 1
            continue
        if table:
            flush()
        heading = re.match(r"^(#{1,4}) (.*)$", stripped)
        image = _IMAGE_LINE.match(stripped)
        if not stripped:
            flush()
        elif heading:
            flush()
            level, title = len(heading.group(1)), heading.group(2)
            if level == 1:
                out.append(f"<h1>{_inline(title, links)}</h1>")
            else:
                slug = _slug(title, taken)
                if level <= 3:
                    toc.append((level, slug, title))
                if level == 2:  # each ## heading opens a <section> that runs to the next one
                    out.append("</section><section>" if in_section else "<section>")
                    in_section = True
                out.append(f'<h{level} id="{slug}">{_inline(title, links)}</h{level}>')
        elif image:
            flush()
            out.append(_picture_html(image.group(1), image.group(2), folder))
        elif stripped.startswith("- "):
            if paragraph:
                flush()
            items.append(stripped[2:])
        elif re.fullmatch(r"\*\*[^*]+\*\*", stripped):
            flush()
            out.append(f'<p class="caption">{_inline(stripped, links)}</p>')
        else:
            if items:
                flush()
            paragraph.append(stripped)
        i += 1
    flush()
    if in_section:
        out.append("</section>")
    return out


_STYLE = """
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color: #1d2430;
       margin: 0; background: #f7f8fa; }
main { max-width: 1180px; margin: 0 auto; padding: 16px 28px 60px; background: #fff; }
h1 { font-size: 26px; margin: 12px 0 6px; }
h2 { font-size: 20px; margin: 34px 0 8px; padding-top: 8px; border-top: 2px solid #d9dee7; }
h3 { font-size: 17px; margin: 22px 0 6px; }
p.caption { font-weight: 600; margin: 18px 0 4px; }
nav.toc { background: #f1f4f9; border: 1px solid #d9dee7; padding: 8px 18px; margin: 12px 0; }
nav.toc ol { margin: 4px 0; padding-left: 22px; }
nav.toc li.sub { margin-left: 18px; list-style: circle; }
.legend { display: flex; flex-wrap: wrap; gap: 6px 14px; align-items: center; margin: 8px 0; font-size: 13px; }
.legend span.key { display: inline-block; padding: 1px 8px; border-radius: 3px; }
div.table { overflow-x: auto; margin: 8px 0 14px; }
table { border-collapse: collapse; font-size: 13px; }
th, td { border: 1px solid #cfd5de; padding: 3px 7px; vertical-align: top; }
th { background: #e8ecf3; text-align: left; font-weight: 600; }
th.ref { background: #dde3ee; }
td.ref { background: #f3f5f9; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.bad { color: #b00020; font-weight: 700; }
tbody tr:hover td { outline: 1px solid #9aa7bb; }
pre { background: #f4f6f8; border: 1px solid #dde2e8; padding: 8px 10px; overflow-x: auto; font-size: 12px;
      line-height: 1.3; }
code { background: #eef1f5; padding: 0 3px; border-radius: 3px; font-size: 0.92em; }
figure { margin: 10px 0 18px; }
figure img { max-width: 100%; height: auto; border: 1px solid #dde2e8; }
figcaption { font-size: 12px; color: #5a6577; }
p.missing { color: #b00020; }
.viewer iframe { width: 100%; height: 760px; border: 1px solid #cfd5de; background: #fff; }
.viewer button { font: inherit; padding: 6px 14px; margin: 6px 0; cursor: pointer; }
.meta { color: #5a6577; font-size: 13px; }
"""

_SCRIPT = """
async function cemsimShowViewer(button) {
  const box = button.closest('.viewer');
  const data = document.getElementById(box.dataset.source).textContent.trim();
  const bytes = Uint8Array.from(atob(data), c => c.charCodeAt(0));
  let text;
  try {
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream('gzip'));
    text = await new Response(stream).text();
  } catch (e) {
    box.querySelector('.status').textContent = 'This browser cannot unpack the embedded page (' + e +
      '); open the file beside this one instead.';
    return;
  }
  const frame = document.createElement('iframe');
  frame.title = box.dataset.title;
  frame.addEventListener('load', () => { box.dataset.loaded = 'yes'; });
  frame.srcdoc = text;
  box.appendChild(frame);
  button.remove();
  box.querySelector('.status').textContent = '';
}
"""


def _ratio_css():
    return "\n".join(f".{css} {{ background: {colour}; }}" for _f, css, colour in RATIO_BANDS)


def _legend():
    keys, lower = [], 1.0
    for factor, css, _colour in RATIO_BANDS:
        if math.isinf(factor):
            text = f"further: below {1 / lower:.3f} or above {lower:.3f}"
        else:
            text = f"within {100 * (factor - 1):.0f} % ({1 / factor:.3f}-{factor:.3f})"
        keys.append(f'<span class="key {css}">{text}</span>')
        lower = factor
    return ('<div class="legend"><b>ratio (cemsim / report), coloured by how far it is from 1:</b> ' + " ".join(keys)
            + ' <span>(r and 1/r alike). Shaded columns hold the report\'s values.</span></div>')


def report_page_html(lines, folder, *, viewer=None, title="cemsim reproduction report"):
    """The reproduction report as one self-contained HTML page (a string).

    Parameters
    ----------
    lines : list of str
        The report's block lines, as :func:`cemsim.reproduce.reproduce` builds them for ``report.md``.
    folder : str or Path
        The folder the pictures named in ``lines`` are in (they are inlined from there).
    viewer : str, optional
        File name in ``folder`` of the 3D mode-shape page (``cemsim view modes``) to carry inside the page; links
        to it in ``lines`` then point at its section.
    title : str
        The page title.

    Returns
    -------
    str
    """
    folder = Path(folder)
    links, viewer_html, viewer_data = {}, "", ""
    viewer_path = None if viewer is None else folder / viewer
    if viewer_path is not None and viewer_path.is_file():
        links[viewer] = "#mode-shapes-in-3d"
        packed = base64.b64encode(gzip.compress(viewer_path.read_bytes(), compresslevel=9, mtime=0)).decode("ascii")
        size = viewer_path.stat().st_size / 1e6
        viewer_data = f'<script type="application/octet-stream" id="viewer-data">{packed}</script>'
        viewer_html = (
            '<h2 id="mode-shapes-in-3d">Mode shapes in 3D</h2>'
            f'<div class="viewer" data-source="viewer-data" data-title="{html.escape(viewer)}">'
            f"<p>The 3D mode-shape page ({html.escape(viewer)}, {size:.1f} MB, meshcat's offline viewer) is carried "
            "inside this page: drag to rotate, scroll to zoom, the panel on its right toggles the modes and scrubs the "
            f'animation. The same page is the file <a href="{html.escape(viewer)}">{html.escape(viewer)}</a> beside '
            "this one.</p>"
            '<button type="button" onclick="cemsimShowViewer(this)">Show the 3D mode shapes (WebGL)</button>'
            '<span class="status"></span></div>')
    elif viewer is not None:
        viewer_html = (f'<h2 id="mode-shapes-in-3d">Mode shapes in 3D</h2><p class="missing">(the 3D page '
                       f"{html.escape(viewer)} was not found beside the report)</p>")
    toc = []
    body = _render_body(lines, folder, links, toc)
    if viewer_html:
        toc.append((2, "mode-shapes-in-3d", "Mode shapes in 3D"))
        viewer_html = f"<section>{viewer_html}</section>"
    # the title line (h1) and the paragraph under it go above the legend and the table of contents
    head, rest = [], list(body)
    while rest and (rest[0].startswith("<h1") or (head and rest[0].startswith("<p") and len(head) < 2)):
        head.append(rest.pop(0))
    toc_html = ['<nav class="toc"><b>Contents</b><ol>']
    for level, slug, text in toc:
        cls = ' class="sub"' if level == 3 else ""
        toc_html.append(f'<li{cls}><a href="#{slug}">{_inline(text, {})}</a></li>')
    toc_html.append("</ol></nav>")
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{_STYLE}{_ratio_css()}</style>", f"<script>{_SCRIPT}</script>", "</head><body><main>",
        *head, _legend(), "".join(toc_html), *rest, viewer_html, viewer_data, "</main></body></html>", ""])

