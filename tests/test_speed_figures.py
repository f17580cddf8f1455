"""Figure rendering without the layout engine that ``tight_layout`` leaves behind (designer.report.figures).

The SVG and PNG bytes are those of the path they replace (``tight_layout``,
then ``savefig`` with matplotlib's placeholder engine, which draws the figure
once more before rendering), and ``savefig`` now draws each figure once.
"""

from __future__ import annotations

import numpy as np

from designer.report import figures as F


def _figure():
    fig, ax = F.figure(1, 2, width_in=8.0, height_in=3.2)
    x = np.arange(1, 31)
    for i in range(4):
        ax[0, 0].semilogy(x, np.exp(-x / (3.0 + i)) + 1e-3, lw=1, label=f"law {i}")
    ax[0, 0].legend(fontsize=7)
    ax[0, 0].set_xlabel("trial")
    f = np.logspace(0, 4, 400)
    ax[0, 1].loglog(f, 1 / (1 + (f / 300.0) ** 2), label="|T|")
    ax[0, 1].set_xlabel("frequency [Hz]")
    ax[0, 1].set_title("$|T_u|$")
    return fig


def _old_svg_and_png() -> tuple[bytes, bytes]:
    import matplotlib.pyplot as plt

    fig = _figure()
    fig.tight_layout()  # leaves matplotlib's placeholder layout engine on the figure
    svg = F.to_svg(fig)
    png = F.to_png(fig, 70, layout=False)
    plt.close(fig)
    return svg, png


def test_rendered_bytes_are_those_of_the_old_path():
    old_svg, old_png = _old_svg_and_png()
    with F.figure_options(dpi=70, png=True):
        block = F.to_block(_figure(), "x", "caption")
    assert block.svg == old_svg
    assert block.png == old_png
    assert F.to_png(_figure(), 70) == old_png


def test_savefig_draws_once(monkeypatch):
    from matplotlib.figure import Figure as MplFigure

    draws = []
    original = MplFigure.draw

    def counting_draw(self, renderer):
        draws.append(type(renderer).__name__)
        return original(self, renderer)

    monkeypatch.setattr(MplFigure, "draw", counting_draw)
    F.to_block(_figure(), "x", "caption")
    assert len(draws) == 1


def _decimate_reference(x, *ys, n_bins=600, log=False):
    """The thinning as it was: per bin, ``argmax`` and ``argmin`` of each split-off run."""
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
        keep.append(starts + np.array([np.argmax(s) for s in np.split(v, starts[1:])], dtype=int))
        keep.append(starts + np.array([np.argmin(s) for s in np.split(v, starts[1:])], dtype=int))
    idx = np.unique(np.concatenate(keep + [np.array([x.size - 1])]))
    return (x[idx], *(np.asarray(y)[idx] for y in ys))


def test_decimate_keeps_the_samples_of_the_per_bin_search():
    rng = np.random.default_rng(1)
    for n in (1500, 5000, 26400):
        x = np.geomspace(1.0, 13200.0, n)
        y = rng.standard_normal(n)
        y[::7] = np.nan
        ties = np.round(rng.standard_normal(n), 1) + 1j * np.round(rng.standard_normal(n), 1)
        spikes = np.zeros(n)
        spikes[100] = np.inf
        for log in (False, True):
            for n_bins in (300, 600):
                got = F.decimate(x, y, ties, spikes, n_bins=n_bins, log=log)
                want = _decimate_reference(x, y, ties, spikes, n_bins=n_bins, log=log)
                assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(got, want))
