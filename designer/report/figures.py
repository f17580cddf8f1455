"""Figure helpers: matplotlib (Agg) to deterministic SVG and PNG bytes.

Stages build their figures with :func:`figure` and turn them into
:class:`~designer.report.blocks.Figure` blocks with :func:`to_block`. A figure
is rendered once, as SVG (vector: embedded in ``report.html``, written to
``figures/<name>.svg``, referenced by ``report.md``). A PNG at ``report.dpi``
is rendered only where it is needed: when the SVG would be larger than
:data:`SVG_MAX_BYTES` (dense noisy traces; the report then embeds the PNG and
stays one file of a reasonable size), or when the problem file asks for PNGs
(``[report] png = true``: ``figures/<name>.png`` beside every SVG, referenced
by ``report.md``). :func:`figure_options` sets both for the figures built
inside it (the pipeline's runner applies the ``[report]`` table);
:func:`decimate` thins dense curves to what the eye can resolve before they
are drawn, and :func:`line_style` gives more distinct curves than the colour
cycle has colours.
"""

from __future__ import annotations

import contextvars
import io
import re
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Iterator

import numpy as np

from designer.report.blocks import Figure

if TYPE_CHECKING:  # matplotlib is imported when a figure is drawn, not with the package
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure as MplFigure

__all__ = ["figure", "to_png", "to_svg", "to_block", "bode_axes", "decimate", "line_style", "SVG_MAX_BYTES",
           "FigureOptions", "figure_options"]

_DPI = 110


@dataclass(frozen=True, kw_only=True)
class FigureOptions:
    """How :func:`to_block` renders (the ``[report]`` keys ``dpi`` and ``png``).

    Parameters
    ----------
    dpi : int
        Resolution of the PNGs.
    png : bool
        Render a PNG of every figure (default: only of a figure whose SVG is too large).
    """

    dpi: int = _DPI
    png: bool = False


_OPTIONS: contextvars.ContextVar[FigureOptions] = contextvars.ContextVar("designer_report_figures",
                                                                         default=FigureOptions())


@contextmanager
def figure_options(*, dpi: int = _DPI, png: bool = False) -> Iterator[None]:
    """Render the figures built inside the block with these options (the ``[report]`` table).

    Parameters
    ----------
    dpi : int
        Resolution of the PNGs (``report.dpi``).
    png : bool
        A PNG of every figure too (``report.png``).
    """
    token = _OPTIONS.set(FigureOptions(dpi=int(dpi), png=bool(png)))
    try:
        yield
    finally:
        _OPTIONS.reset(token)


#: Largest SVG embedded in the HTML report; a larger figure is embedded as its PNG [bytes].
SVG_MAX_BYTES = 700_000
_PATH_DATA = re.compile(r'\bd="[^"]*"')
_COORD = re.compile(r"(\d+\.\d\d)\d+")
_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray",
            "tab:olive", "tab:cyan")
_DASHES = ("-", "--", ":", "-.")


def line_style(i: int) -> dict[str, Any]:
    """Colour and dash of the ``i``-th curve: the 10 colours solid, then the same colours dashed, dotted,
    dash-dotted (for figures whose dashes do not already mean something else).

    Parameters
    ----------
    i : int
        Curve index.
    """
    return {"color": _COLOURS[i % len(_COLOURS)], "ls": _DASHES[(i // len(_COLOURS)) % len(_DASHES)]}


def decimate(x: np.ndarray, *ys: np.ndarray, n_bins: int = 600, log: bool = False) -> tuple[np.ndarray, ...]:
    """Thin a dense curve for drawing: in each of ``n_bins`` bins of ``x`` the first sample and the samples
    of each ``y``'s minimum and maximum are kept, so peaks and notches stay where they are.

    Parameters
    ----------
    x : ndarray
        Increasing abscissa.
    *ys : ndarray
        Ordinates on ``x`` (real; complex curves are binned on their modulus).
    n_bins : int
        Bins (a curve keeps at most about ``3 n_bins`` points).
    log : bool
        Bins equal on a logarithmic ``x`` (frequency axes).

    Returns
    -------
    tuple of ndarray
        ``x`` and each ``y`` at the kept samples.
    """
    x = np.asarray(x)
    if x.size <= 3 * n_bins:
        return (x, *(np.asarray(y) for y in ys))
    xs = np.log(np.maximum(x, np.finfo(float).tiny)) if log else x.astype(float)
    edges = np.linspace(xs[0], xs[-1], n_bins + 1)
    b = np.clip(np.searchsorted(edges, xs, side="right") - 1, 0, n_bins - 1)
    starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
    keep = [starts]
    for y in ys:
        v = np.abs(y) if np.iscomplexobj(y) else np.asarray(y, float)
        v = np.where(np.isfinite(v), v, 0.0)
        keep.append(_first_where(v, np.maximum.reduceat(v, starts), starts))
        keep.append(_first_where(v, np.minimum.reduceat(v, starts), starts))
    idx = np.unique(np.concatenate(keep + [np.array([x.size - 1])]))
    return (x[idx], *(np.asarray(y)[idx] for y in ys))


def _first_where(v: np.ndarray, extreme: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Per run ``v[starts[b]:starts[b + 1]]``, the index of its first sample equal to ``extreme[b]``.

    With ``extreme`` the run's maximum (minimum) this is ``argmax`` (``argmin``) of each run, as
    numpy's takes the first of equal values, found for all runs at once.
    """
    lengths = np.diff(np.r_[starts, v.size])
    idx = np.where(v == np.repeat(extreme, lengths), np.arange(v.size), v.size)
    return np.minimum.reduceat(idx, starts)


_MATHTEXT_CACHE_MAX = 4096
_MATHTEXT_LOCK = threading.Lock()


def _share_mathtext_cache() -> None:
    """Parse each mathtext string once per process (per size and resolution), not once per figure.

    Matplotlib caches a parsed mathtext string (every tick label of a log
    axis, ``$10^{3}$``) per parser object, and every SVG renderer makes its
    own parser, so each figure parsed its labels again, twice (layout and
    drawing). The parse depends only on the parser's output type and the
    arguments matplotlib keys its cache with, so one cache keyed on those
    serves every parser (the same results, found once). Matplotlib's own cache
    stays when its method does not have the expected form.
    """
    from matplotlib import mathtext

    cls = mathtext.MathTextParser
    parse = getattr(cls._parse_cached, "__wrapped__", None)
    if parse is None or getattr(cls._parse_cached, "_designer_shared", False):
        return
    cache: dict[tuple, Any] = {}

    def parse_shared(self, s, dpi, prop, antialiased, load_glyph_flags):
        key = (self._output_type, s, dpi, prop, antialiased, load_glyph_flags)
        with _MATHTEXT_LOCK:
            hit = cache.get(key)
        if hit is None:
            hit = parse(self, s, dpi, prop, antialiased, load_glyph_flags)
            with _MATHTEXT_LOCK:
                if len(cache) >= _MATHTEXT_CACHE_MAX:
                    cache.clear()
                cache[key] = hit
        return hit

    parse_shared._designer_shared = True
    cls._parse_cached = parse_shared


def figure(nrows: int = 1, ncols: int = 1, width_in: float = 7.5, height_in: float = 3.6,
           **kw: Any) -> tuple[MplFigure, np.ndarray]:
    """A new figure and its axes (Agg backend, no display needed).

    Parameters
    ----------
    nrows, ncols : int
        Grid of axes.
    width_in, height_in : float
        Size [in].
    **kw
        Passed to ``plt.subplots``.

    Returns
    -------
    tuple
        The figure and its axes as a 2-D array (``squeeze=False``).
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    _share_mathtext_cache()

    fig, ax = plt.subplots(nrows, ncols, figsize=(width_in, height_in), squeeze=False, **kw)
    for a in ax.ravel():
        a.grid(True, which="both", alpha=0.3)
    return fig, ax


def _tight_layout(fig: MplFigure) -> None:
    """``tight_layout`` once, leaving the figure without a layout engine.

    ``Figure.tight_layout`` leaves a placeholder engine behind, and
    ``savefig`` draws a figure that has any engine once more (with drawing
    switched off) before it renders: every tick and text metric computed a
    second time for a layout that is already fixed. Without the engine the
    render is the same and the extra pass is not made.
    """
    fig.tight_layout()
    fig.set_layout_engine(None)


def to_png(fig: MplFigure, dpi: int = _DPI, layout: bool = True) -> bytes:
    """Render and close ``fig``; PNG metadata stripped so bytes are reproducible.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure (closed afterwards).
    dpi : int
        Resolution.
    layout : bool
        Apply ``tight_layout`` first (off when the caller already has).
    """
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    if layout:
        _tight_layout(fig)
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def to_svg(fig: MplFigure) -> bytes:
    """The figure as SVG with text kept as text and reproducible ids (the figure stays open).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    """
    import matplotlib

    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": "designer", "svg.fonttype": "none"}):
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
    # path coordinates to 0.01 pt (far below a screen pixel) instead of 1e-6 pt: a third of the size
    return _PATH_DATA.sub(lambda m: _COORD.sub(r"\1", m.group(0)), buf.getvalue().decode()).encode()


def to_block(fig: MplFigure, name: str, caption: str, dpi: int | None = None, vector: bool = True,
             png: bool | None = None) -> Figure:
    """A report :class:`~designer.report.blocks.Figure` from a matplotlib figure, rendered once (module doc).

    The layout is computed once (``tight_layout``), then the SVG is rendered;
    the PNG only when the SVG is dropped or a PNG is asked for. ``fig`` is
    closed afterwards.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    name : str
        File stem.
    caption : str
        Caption (cite the report's figure).
    dpi : int, optional
        Resolution of the PNG (default: the one set by :func:`figure_options`, else 110).
    vector : bool
        Render the SVG (dropped when larger than :data:`SVG_MAX_BYTES`); False: the PNG only.
    png : bool, optional
        Render the PNG too (default: as :func:`figure_options` says; without an SVG the PNG is always rendered).
    """
    import matplotlib.pyplot as plt

    opts = _OPTIONS.get()
    _tight_layout(fig)
    svg = to_svg(fig) if vector else None
    if svg is not None and len(svg) > SVG_MAX_BYTES:
        svg = None
    want_png = opts.png if png is None else png
    if svg is None or want_png:
        return Figure(name=name, caption=caption, svg=svg,
                      png=to_png(fig, opts.dpi if dpi is None else dpi, layout=False))
    plt.close(fig)
    return Figure(name=name, caption=caption, svg=svg)


def bode_axes(height_in: float = 4.8) -> tuple[MplFigure, Axes, Axes]:
    """Figure with magnitude [dB] and phase [deg] axes over frequency [Hz].

    Parameters
    ----------
    height_in : float
        Figure height [in].
    """
    fig, ax = figure(2, 1, height_in=height_in, sharex=True)
    ax[0, 0].set_ylabel("magnitude [dB]")
    ax[1, 0].set_ylabel("phase [deg]")
    ax[1, 0].set_xlabel("frequency [Hz]")
    for a in ax[:, 0]:
        a.set_xscale("log")
    return fig, ax[0, 0], ax[1, 0]
