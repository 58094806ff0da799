"""Markdown reports from the Jinja2 templates in `report/templates/`.

The numbers and the logic of a finding are computed in Python and handed to a template
as plain values; the wording lives in the template file, where it can be read and
changed as text.
"""

from __future__ import annotations

from functools import cache
from typing import Any


@cache
def _environment() -> Any:
    from jinja2 import Environment, PackageLoader, StrictUndefined

    # Markdown, not HTML: nothing to escape. StrictUndefined: a missing value is an error,
    # never an empty cell.
    return Environment(loader=PackageLoader("testbench.report", "templates"),
                       undefined=StrictUndefined, autoescape=False, trim_blocks=True,
                       lstrip_blocks=True, keep_trailing_newline=True)


def render(template: str, **context: Any) -> str:
    """The named template rendered with `context`."""
    return _environment().get_template(template).render(**context)


__all__ = ["render"]
