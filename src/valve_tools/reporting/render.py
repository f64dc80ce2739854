"""Documents from Jinja2 templates (``templates/``): one content, Markdown and HTML.

A document's content is written once, in a template that builds it from blocks (heading,
paragraph, bullets, table, image, code) with the macros of a format: ``markdown.j2`` or
``html.j2``, imported by the content template as ``doc``. Each block macro marks its
output (``BLOCK_START`` ... ``BLOCK_END``), so the layout of the content template (its
line breaks and indentation) never leaks into the document; ``render_document`` joins the
blocks as the format wants them (Markdown: a blank line between blocks; HTML: one line per
block inside the page of ``page.html.j2``). Text uses a tiny inline subset, `code` and
**bold**, which the HTML macros turn into elements after escaping.

Autoescaping is off: the content template holds raw text, and the HTML macros escape
every piece of it exactly once (``inline``, ``attr``).
"""

import base64
import html
import re
from pathlib import Path

from jinja2 import Environment, PackageLoader, StrictUndefined

BLOCK_START, BLOCK_END = "\x02", "\x03"
_BLOCK = re.compile(f"{BLOCK_START}(.*?){BLOCK_END}", re.S)
_NUMBER = re.compile(r"^\(?[-+]?(\d[\d.,]*(e[-+]?\d+)?|\.\d+)( ?%)?\)?$|^-$")
_ITEM = re.compile(r"^[ \t]*\* ", re.M)


def num(value, spec, missing="-"):
    """``value`` formatted with the format ``spec`` (e.g. ".4f"), or ``missing`` for None."""
    return missing if value is None else format(value, spec)


def scale(value, factor):
    """``value`` times ``factor`` (a change of unit, e.g. 1e-5 from Pa to bar), None kept."""
    return None if value is None else value * factor


def fixed(value, factor=1.0, digits=4):
    """``value`` times ``factor`` with ``digits`` decimals, or "-" for None."""
    return "-" if value is None else f"{value * factor:.{digits}f}"


def percent(fraction):
    """A fraction as a signed percentage with two decimals ("+5.00 %"), or "-" for None."""
    return "-" if fraction is None else f"{fraction * 100:+.2f} %"


def sci(value, digits=2):
    """``value`` in exponent notation with ``digits`` decimals, or "-" for None."""
    return "-" if value is None else f"{value:.{digits}e}"


def oneline(text):
    """The text with its line breaks and runs of blanks turned into single spaces."""
    return " ".join(str(text).split())


def items(text):
    """The items of a bullet list written as lines that start with "* ", each on one line."""
    return [oneline(item) for item in _ITEM.split(str(text)) if item.strip()]


def inline(text):
    """HTML of the inline subset: escaped text, `code` and **bold** as elements."""
    text = html.escape(str(text), quote=False)
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", text)


def attr(text):
    """The text escaped for an HTML attribute value."""
    return html.escape(str(text))


def prefix(text, start):
    """``start`` followed by the text."""
    return f"{start}{text}"


def alignment(right):
    """A Markdown table's alignment cell: right-aligned (numbers) or not."""
    return "---:" if right else "---"


def numeric_columns(header, rows):
    """True for the columns whose cells are all numbers (right-aligned)."""
    return [bool(rows) and all(_NUMBER.match(str(row[i]).split(" (")[0].strip())
                               for row in rows) for i in range(len(header))]


ENVIRONMENT = Environment(loader=PackageLoader("valve_tools.reporting", "templates"),
                          autoescape=False, undefined=StrictUndefined, trim_blocks=True,
                          lstrip_blocks=True, keep_trailing_newline=True,
                          extensions=["jinja2.ext.do"])
ENVIRONMENT.filters.update(num=num, sci=sci, scale=scale, fixed=fixed, percent=percent, oneline=oneline, items=items, inline=inline,
                           attr=attr, prefix=prefix, alignment=alignment)
ENVIRONMENT.globals.update(numeric_columns=numeric_columns, BLOCK_START=BLOCK_START,
                           BLOCK_END=BLOCK_END)


def _blocks(text, template):
    """The marked blocks of a rendered content template (anything else must be blanks)."""
    stray = _BLOCK.sub("", text).strip()
    if stray:
        raise ValueError(f"{template}: text outside a block: {stray[:80]!r}")
    return _BLOCK.findall(text)


def render_document(template, context, images=()):
    """(Markdown, HTML) of the content template ``template`` with ``context``.

    ``images``: paths of the PNG files the document shows (by file name, as the Markdown
    links them); the HTML embeds them as data: URIs. ``context`` must hold ``title``.
    """
    content = ENVIRONMENT.get_template(template)
    markdown = _blocks(content.render(context, format="markdown"), template)
    embedded = {Path(path).name: base64.b64encode(Path(path).read_bytes()).decode("ascii")
                for path in images}
    blocks = _blocks(content.render(context, format="html", images=embedded), template)
    page = ENVIRONMENT.get_template("page.html.j2").render(title=context["title"],
                                                          blocks=blocks)
    return "\n\n".join(markdown) + "\n", page


def render_markdown(template, context):
    """Markdown of a plain Markdown template (no blocks, no HTML counterpart)."""
    return ENVIRONMENT.get_template(template).render(context)
