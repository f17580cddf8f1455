"""The ``[report]`` table."""

from __future__ import annotations

from dataclasses import dataclass

from designer.problem.fields import check_params, param

__all__ = ["ReportSpec"]


@dataclass(frozen=True, kw_only=True)
class ReportSpec:
    """Report options."""

    title: str = param("", doc="report title (default: the problem name)")
    dpi: int = param(110, doc="resolution of the PNG figures", min=50, max=300)
    png: bool = param(False, doc="write every figure as PNG too (figures/<name>.png, shown by report.md); "
                                 "default: SVG only, PNG only for a figure whose SVG is too large")

    def __post_init__(self) -> None:
        check_params(self)
