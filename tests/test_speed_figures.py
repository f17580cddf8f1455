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
