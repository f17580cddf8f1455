"""Make ``nss_v1_frd.csv``: a "measured" frequency response of the NSS Ver.1 plant.

How the data were made (run ``python problems/data/make_nss_frd.py`` to
regenerate the same bytes):

* plant: NSS HDD benchmark Ver.1, double-integrator rigid body, 10 us input
  dead time, sampled with a zero-order hold at 26 400 Hz
  (``designer.plants.nss_v1().discretize(1/26400)``), i.e. what a swept-sine
  measurement through the servo's own DAC/ADC sees;
* grid: 1500 points, log-spaced from 50 Hz to 13.1 kHz, plus 40 points
  within +-1 % of each flexible mode (3, 4.1, 5, 8.2, 12.3 kHz) so the
  lightly damped peaks are resolved, as an engineer would densify a sweep;
* noise: multiplicative complex Gaussian, 1 % (about 0.09 dB / 0.6 deg) per
  point, numpy default_rng(20071201);
* columns ``f_hz, re, im`` (track/A), round-trip floats.
"""

from pathlib import Path

import numpy as np

from designer.plants import NSS_TS_S, nss_v1


def main() -> None:
    plant = nss_v1().discretize(NSS_TS_S)
    f = list(np.geomspace(50.0, 13100.0, 1500))
    for fm in (3000.0, 4100.0, 5000.0, 8200.0, 12300.0):
        f += list(np.linspace(0.99 * fm, 1.01 * fm, 40))
    f = np.unique(np.round(np.array(f), 6))
    h = plant.freqresp(f)
    rng = np.random.default_rng(20071201)
    h = h * (1 + 0.01 * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) / np.sqrt(2))
    out = Path(__file__).with_name("nss_v1_frd.csv")
    lines = ["# NSS Ver.1 sampled plant (ZOH, 26.4 kHz, 10 us dead time) + 1 % complex noise; see make_nss_frd.py",
             "f_hz,re,im"]
    lines += [f"{float(x)!r},{float(y.real)!r},{float(y.imag)!r}" for x, y in zip(f, h)]
    out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
