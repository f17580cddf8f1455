"""The report's vocabulary: figures, tables, text, certificates and sections.

Every stage and every report section builds its part of the report from these
records; :mod:`designer.report.render` turns them into HTML and Markdown.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

__all__ = ["Figure", "Table", "Text", "Certificate", "ROLES", "ROLE_TEXT", "ReportSection", "Block"]

#: Whose check a certificate is: the deployed design (what the coefficient files hold, the exit status and the
#: verified flag judge), the report's replica (kept for the side-by-side), or a study beside them.
ROLES = ("deployed", "replica", "study")

#: What each role means, for the report's certificate table.
ROLE_TEXT = {
    "deployed": "a check of what the coefficient files hold (stability on every plant case, ILC convergence, the "
                "quantised re-verification, the problem file's limits); any failure makes the run unverified",
    "replica": "a check of the report's design reproduced beside the deployed one (e.g. the nominal-plant ILC "
               "design); a failure is a finding",
    "study": "a study's target beside the report's published numbers; a failure is a finding",
}


@dataclass(frozen=True, kw_only=True)
class Figure:
    """A rendered figure: its SVG, its PNG, or both (at least one).

    Parameters
    ----------
    name : str
        File stem (``figures/<name>.svg``, ``figures/<name>.png``).
    caption : str
        Caption shown under the figure (cite the report's figure number).
    svg : bytes, optional
        The figure as SVG (vector): embedded in the HTML report, written to ``figures/<name>.svg`` and, without
        a PNG, referenced by the Markdown report.
    png : bytes, optional
        The figure as PNG: written to ``figures/<name>.png`` and referenced by the Markdown report; embedded in
        the HTML report when there is no SVG (one larger than its size cap).
    """

    name: str
    caption: str
    svg: bytes | None = None
    png: bytes | None = None

    def __post_init__(self) -> None:
        if self.svg is None and self.png is None:
            raise ValueError(f"figure {self.name!r} has neither an SVG nor a PNG")

    @property
    def files(self) -> dict[str, bytes]:
        """``{relative path: bytes}`` of the figure's files (``figures/<name>.svg`` and/or ``.png``)."""
        out = {}
        if self.svg is not None:
            out[f"figures/{self.name}.svg"] = self.svg
        if self.png is not None:
            out[f"figures/{self.name}.png"] = self.png
        return out

    @property
    def markdown_path(self) -> str:
        """The file the Markdown report shows: the PNG when there is one (asked for, or the SVG too large)."""
        return f"figures/{self.name}.{'png' if self.png is not None else 'svg'}"


@dataclass(frozen=True)
class Table:
    """A table with a header row.

    Parameters
    ----------
    header : tuple of str
        Column titles.
    rows : tuple of tuple
        One tuple of cell values per row (numbers are formatted when rendered).
    caption : str
        Caption shown above the table.
    """

    header: tuple[str, ...]
    rows: tuple[tuple[Any, ...], ...]
    caption: str = ""


@dataclass(frozen=True)
class Text:
    """A paragraph (plain text; blank lines separate paragraphs).

    Parameters
    ----------
    text : str
        The paragraph.
    """

    text: str


@dataclass(frozen=True)
class Certificate:
    """One pass/fail check with its measured value and limit.

    Parameters
    ----------
    name : str
        What is checked.
    passed : bool
        Outcome.
    value : str
        The value found, with its unit.
    limit : str
        The limit it is checked against.
    note : str
        Why it failed, or what else the reader should know.
    role : {"deployed", "replica", "study"}
        Whose check it is (:data:`ROLES`). Only the deployed design's
        certificates decide the exit status and the verified flag; a failed
        replica or study check is a finding.
    """

    name: str
    passed: bool
    value: str
    limit: str
    note: str = ""
    role: Literal["deployed", "replica", "study"] = "deployed"

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"certificate role must be one of {ROLES}, got {self.role!r}")


#: What a report section holds.
Block = Figure | Table | Text


@dataclass(frozen=True)
class ReportSection:
    """A report section: a title and its blocks in order.

    Parameters
    ----------
    title : str
        Section title.
    blocks : tuple of Figure, Table or Text
        The content, in reading order.
    """

    title: str
    blocks: tuple[Block, ...] = ()
