"""Markdown reports from the Jinja2 templates in `report/templates/`.

The numbers and the logic of a finding are computed in Python and handed to a template
as plain values; the wording lives in the template file, where it can be read and
changed as text.
"""

from __future__ import annotations

import math
import re
from functools import cache
from typing import Any


def fmt(x: Any, spec: str = "g", none: str | None = None) -> str:
    """`format(x, spec)`; with `none` given, a missing or non-finite x prints as `none`
    (stability.json stores NaN and infinity as null). Without it None is an error."""
    from jinja2 import Undefined

    if isinstance(x, Undefined):
        str(x)  # StrictUndefined: raises UndefinedError naming the missing value
    if none is not None and (x is None or (isinstance(x, float) and not math.isfinite(x))):
        return none
    return format(x, spec)


def oneline(text: str) -> str:
    """A paragraph wrapped in the template source as one Markdown line: each line break
    with the indentation around it becomes one space. Used as `{% filter oneline %}`."""
    text = re.sub(r"[ \t]*\n\s*", " ", text.strip())
    return text + "\n" if text else ""


@cache
def _environment() -> Any:
    from jinja2 import Environment, PackageLoader, StrictUndefined

    # Markdown, not HTML: nothing to escape. StrictUndefined: a missing value is an error,
    # never an empty cell.
    env = Environment(loader=PackageLoader("testbench.report", "templates"),
                      undefined=StrictUndefined, autoescape=False, trim_blocks=True,
                      lstrip_blocks=True, keep_trailing_newline=True)
    env.filters.update(fmt=fmt, oneline=oneline)
    return env


def render(template: str, **context: Any) -> str:
    """The named template rendered with `context`."""
    return _environment().get_template(template).render(**context)


__all__ = ["fmt", "oneline", "render"]
