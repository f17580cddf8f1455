"""The NSS benchmark disturbance profile (report 3.5.2 and the IEEJ NSS HDD benchmark's disturbance model).

=========  =====================  ==========================================
signal     where                  model
=========  =====================  ==========================================
``w``      plant input [A]        white Gaussian, sigma 1e-4 A per sample
``eta``    output [track]         flutter: 9 resonant filters
                                  ``a_i sqrt(2 Ts) 2 zeta_i w_i^2 / (s^2 + 2 zeta_i w_i s + w_i^2)``
                                  driven by unit-PSD white noise
``nu``     output [track]         repeatable runout: 1x, 2x, 3x spindle
                                  harmonics (seeded phases) + written-in RRO
                                  (one revolution, repeated)
``n``      measurement [track]    white Gaussian, sigma 0.015 track
=========  =====================  ==========================================

``w``, ``eta`` and ``n`` are fresh every trial; ``nu`` is identical in every
trial. Each source draws from its own stream of a seeded
:class:`numpy.random.Generator` (``SeedSequence([seed, trial, source])``), so
a trial's realisation does not depend on the order trials are generated in,
nor on which other sources are turned on.

The unit-white-noise convention of the benchmark: ``randn / sqrt(2 Ts)`` at
sample time ``Ts`` has a one-sided PSD of 1 per Hz, so the flutter filter
input ``a_i sqrt(2 Ts) * randn / sqrt(2 Ts) = a_i randn`` is held over each
sample (zero-order hold) and the filters are discretised exactly (ZOH).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np
import scipy.signal as sig

from designer.errors import SpecError
from designer.lti._common import frozen_array
from designer.plants.frd import csv_number, data_rows
from designer.problem.fields import check_params, param
from designer.problem.spec import Problem

__all__ = ["FlutterMode", "DisturbanceSpec", "Disturbance", "DisturbanceGenerator", "NSS_FLUTTER",
           "read_written_in_csv"]


@dataclass(frozen=True, kw_only=True)
class FlutterMode:
    """One flutter filter of the benchmark."""

    f_hz: float = param(doc="resonance frequency", unit="Hz", gt=0, max=1e7)
    zeta: float = param(doc="damping ratio", gt=0)
    amplitude_track: float = param(doc="filter gain a_i", unit="track", min=0)

    def __post_init__(self) -> None:
        check_params(self)


#: The benchmark's 9 flutter filters (f [Hz], zeta, a).
NSS_FLUTTER = tuple(
    FlutterMode(f_hz=f, zeta=z, amplitude_track=a)
    for f, z, a in zip(
        (750, 780, 900, 1020, 1080, 1230, 1800, 3000, 5000),
        (0.01, 0.01, 0.01, 0.01, 0.005, 0.01, 0.005, 0.002, 0.002),
        (0.09, 0.17, 0.20, 0.17, 0.06, 0.09, 0.06, 0.06, 0.12),
    )
)


@dataclass(frozen=True, kw_only=True)
class DisturbanceSpec:
    """Disturbance profile; every source can be scaled (0 turns it off)."""

    force_sigma_a: float = param(1.0e-4, doc="sigma of the input force disturbance w per sample", unit="A", min=0)
    sensor_sigma_track: float = param(0.015, doc="sigma of the sensor noise n", unit="track", min=0)
    flutter_modes: tuple[FlutterMode, ...] = param(NSS_FLUTTER, doc="flutter filters (f_hz, zeta, amplitude_track)",
                                                   max_len=200)
    rro_harmonic_amplitudes_track: tuple[float, ...] = param(
        (0.15, 0.03, 0.006), doc="amplitudes of the 1x, 2x, 3x ... spindle harmonics of nu", unit="track", min=0,
        max_len=1000)
    spindle_rpm: float = param(7200.0, doc="spindle speed", unit="rpm", gt=0, max=1e6)
    sectors: int = param(220, doc="servo sectors per revolution (written-in RRO samples per revolution)", min=1,
                        max=1_000_000)
    written_in_sigma_track: float = param(0.0144, doc="sigma of the synthetic written-in RRO", unit="track", min=0)
    written_in_pp_track: float = param(0.092, doc="peak-to-peak of the synthetic written-in RRO", unit="track", min=0)
    written_in_csv: str = param("", doc="path of a recorded written-in RRO (one revolution, track); empty: synthetic")
    force_scale: float = param(1.0, doc="scale of w", min=0)
    flutter_scale: float = param(1.0, doc="scale of eta", min=0)
    rro_scale: float = param(1.0, doc="scale of nu (the report uses 10 in Fig. 4.13)", min=0)
    sensor_scale: float = param(1.0, doc="scale of n", min=0)

    def __post_init__(self) -> None:
        check_params(self)
        if self.written_in_pp_track and self.written_in_sigma_track and \
                self.written_in_pp_track < 2 * self.written_in_sigma_track:
            raise SpecError("written_in_pp_track must be at least twice written_in_sigma_track",
                            key="written_in_pp_track")

    def check_problem(self, problem: Problem) -> None:
        """Flutter filters must settle in a bounded time; a recorded written-in RRO must be readable and hold one
        revolution (checked now, not at run time).

        Parameters
        ----------
        problem : Problem
            The problem this table belongs to (its directory).
        """
        if self.flutter_modes:  # the generator settles each flutter filter for 12 of its slowest time constants
            slowest = min(m.zeta * 2 * np.pi * m.f_hz for m in self.flutter_modes)
            problem.sampling.samples(4 * 12.0 / slowest, "disturbances.flutter_modes",
                                     "the burn-in of the most lightly damped flutter filter (zeta f_hz too small)")
        if self.written_in_csv:
            path = Path(self.written_in_csv)
            read_written_in_csv(path if path.is_absolute() else problem.base_dir / path, self.sectors)

    @property
    def spindle_hz(self) -> float:
        """Rotation frequency [Hz]."""
        return self.spindle_rpm / 60.0

    def without_repeatable(self) -> DisturbanceSpec:
        """Same profile with nu switched off (report Fig. 5.2)."""
        return replace(self, rro_scale=0.0)

    def silent(self) -> DisturbanceSpec:
        """Every source off (deterministic tracking)."""
        return replace(self, force_scale=0.0, flutter_scale=0.0, rro_scale=0.0, sensor_scale=0.0)


@dataclass(frozen=True, kw_only=True)
class Disturbance:
    """One trial's disturbance signals (length N, sample time ``ts_s``).

    Parameters
    ----------
    w_a : numpy.ndarray
        Input force disturbance [A].
    eta_track : numpy.ndarray
        Flutter [track].
    nu_track : numpy.ndarray
        Repeatable runout [track].
    n_track : numpy.ndarray
        Sensor noise [track].
    ts_s : float
        Sample time [s].
    """

    w_a: np.ndarray
    eta_track: np.ndarray
    nu_track: np.ndarray
    n_track: np.ndarray
    ts_s: float

    @property
    def d_track(self) -> np.ndarray:
        """Output disturbance ``eta + nu`` [track]."""
        return self.eta_track + self.nu_track


def read_written_in_csv(path: str | Path, sectors: int) -> np.ndarray:
    """One revolution of recorded written-in RRO [track]: the first column of a CSV file.

    Lines starting with ``#`` are comments; the first row may be a header.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    sectors : int
        Samples per revolution the file must hold.

    Raises
    ------
    SpecError
        Naming the key ``disturbances.written_in_csv``, the file and, for a bad value, its line.
    """
    path = Path(path)
    key = "disturbances.written_in_csv"
    try:
        rows = data_rows(path)
        seq = np.array([csv_number(path, line, "1", r[0] if r else "") for line, r in rows])
    except SpecError as exc:
        raise SpecError(f"written-in RRO: {exc.message}", key=key) from None
    if seq.size != sectors:
        raise SpecError(f"{path}: {seq.size} values, expected one revolution of {sectors} "
                        f"(disturbances.sectors)", key=key)
    return seq


@dataclass(frozen=True, kw_only=True)
class DisturbanceGenerator:
    """Seeded generator of per-trial disturbances.

    Parameters
    ----------
    spec : DisturbanceSpec
        The profile.
    ts_s : float
        Sample time [s].
    n_samples : int
        Samples per trial.
    seed : int
        Base seed.
    base_dir : str or Path, optional
        Directory relative to which ``written_in_csv`` is resolved.
    """

    spec: DisturbanceSpec
    ts_s: float
    n_samples: int
    seed: int = 0
    base_dir: str | Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        nyq = 0.5 / self.ts_s
        for i, m in enumerate(self.spec.flutter_modes):
            if m.f_hz >= nyq:
                raise SpecError(f"flutter mode at {m.f_hz} Hz is at or above Nyquist {nyq} Hz",
                                key=f"disturbances.flutter_modes[{i}].f_hz")
        top = len(self.spec.rro_harmonic_amplitudes_track) * self.spec.spindle_hz
        if top >= nyq:
            raise SpecError(f"RRO harmonic at {top} Hz is at or above Nyquist {nyq} Hz",
                            key="disturbances.rro_harmonic_amplitudes_track")

    # ------------------------------------------------------------- streams
    def _rng(self, *key: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([int(self.seed), *key]))

    @cached_property
    def _flutter_filters(self) -> list[tuple[np.ndarray, np.ndarray, FlutterMode]]:
        """ZOH-discretised ``2 zeta w^2/(s^2 + 2 zeta w s + w^2)`` per mode: (b, a)."""
        out = []
        for m in self.spec.flutter_modes:
            w = 2 * np.pi * m.f_hz
            b, a, _ = sig.cont2discrete(([2 * m.zeta * w * w], [1.0, 2 * m.zeta * w, w * w]), self.ts_s, "zoh")
            out.append((np.ravel(b), np.ravel(a), m))
        return out

    @cached_property
    def _burn_in(self) -> int:
        modes = self.spec.flutter_modes
        if not modes:
            return 0
        slowest = min(m.zeta * 2 * np.pi * m.f_hz for m in modes)
        return int(np.ceil(12.0 / slowest / self.ts_s))  # e^-12 of the initial transient left

    def flutter_sigma_nominal(self) -> float:
        """Exact stationary sigma of ``eta`` for this discretisation [track]."""
        var = 0.0
        for b, a, m in self._flutter_filters:
            imp = sig.lfilter(b, a, np.r_[1.0, np.zeros(self._burn_in * 4)])
            var += (m.amplitude_track * self.spec.flutter_scale) ** 2 * float(np.sum(imp**2))
        return float(np.sqrt(var))

    def flutter_sigma_continuous(self) -> float:
        """Sigma of the continuous flutter model, ``sqrt(sum a_i^2 Ts zeta_i w_i)`` [track]."""
        return float(self.spec.flutter_scale * np.sqrt(sum(
            m.amplitude_track**2 * self.ts_s * m.zeta * 2 * np.pi * m.f_hz for m in self.spec.flutter_modes)))

    # ----------------------------------------------------------- repeatable
    @cached_property
    def written_in_track(self) -> np.ndarray:
        """One revolution of written-in RRO (``sectors`` samples) [track]."""
        s = self.spec
        if s.written_in_csv:
            path = Path(s.written_in_csv)
            if not path.is_absolute() and self.base_dir is not None:
                path = Path(self.base_dir) / path
            return read_written_in_csv(path, s.sectors)
        if s.written_in_sigma_track == 0:
            return np.zeros(s.sectors)
        return _synthetic_sequence(self._rng(0, 1), s.sectors, s.written_in_sigma_track, s.written_in_pp_track)

    def repeatable(self) -> np.ndarray:
        """``nu`` [track] for one trial, identical in every trial (a writable copy of :attr:`_repeatable`)."""
        return self._repeatable.copy()

    @cached_property
    def _repeatable(self) -> np.ndarray:
        """``nu`` [track], computed once: every trial's :class:`Disturbance` shares this read-only array."""
        return frozen_array(self._repeatable_values(), name="nu_track")

    def _repeatable_values(self) -> np.ndarray:
        s = self.spec
        t = np.arange(self.n_samples) * self.ts_s
        nu = np.zeros(self.n_samples)
        if s.rro_scale == 0:
            return nu
        phases = self._rng(0, 0).uniform(0, 2 * np.pi, len(s.rro_harmonic_amplitudes_track))
        for h, (amp, ph) in enumerate(zip(s.rro_harmonic_amplitudes_track, phases), start=1):
            nu += amp * np.sin(2 * np.pi * h * s.spindle_hz * t + ph)
        # The written-in part repeats every revolution (sector rate = sampling rate).
        rev_samples = s.sectors
        samples_per_rev = 1.0 / (s.spindle_hz * self.ts_s)
        if abs(samples_per_rev - rev_samples) > 1e-6:
            idx = np.floor((t * s.spindle_hz % 1.0) * rev_samples).astype(int) % rev_samples
        else:
            idx = np.arange(self.n_samples) % rev_samples
        nu += self.written_in_track[idx]
        return s.rro_scale * nu

    # ------------------------------------------------------- non-repeatable
    def trial(self, j: int) -> Disturbance:
        """All four signals of trial ``j`` (0-based).

        Parameters
        ----------
        j : int
            Trial index (each trial has its own random streams).
        """
        s = self.spec
        n = self.n_samples
        w = s.force_scale * s.force_sigma_a * self._rng(1, j, 0).standard_normal(n)
        nn = s.sensor_scale * s.sensor_sigma_track * self._rng(1, j, 2).standard_normal(n)
        eta = np.zeros(n)
        if s.flutter_scale and s.flutter_modes:
            rng = self._rng(1, j, 1)
            m_tot = n + self._burn_in
            for b, a, m in self._flutter_filters:
                xi = rng.standard_normal(m_tot)
                eta += m.amplitude_track * sig.lfilter(b, a, xi)[self._burn_in:]
            eta *= s.flutter_scale
        return Disturbance(w_a=w, eta_track=eta, nu_track=self._repeatable, n_track=nn, ts_s=self.ts_s)

    def repeatable_only(self) -> Disturbance:
        """What a trial without the non-repetitive sources sees: ``nu`` (shared, read-only); ``w``, ``eta``, ``n`` zero.

        Its ``nu_track`` is the one every :meth:`trial` carries, so a trial
        that ignores ``w``, ``eta`` and ``n`` gives the same numbers from this
        record as from any :meth:`trial` (which draws and filters them).
        """
        zero = frozen_array(np.zeros(self.n_samples), name="zero")
        return Disturbance(w_a=zero, eta_track=zero, nu_track=self._repeatable, n_track=zero, ts_s=self.ts_s)

    def trials(self, n_trials: int, start: int = 0) -> list[Disturbance]:
        """Trials ``start .. start + n_trials - 1``.

        Parameters
        ----------
        n_trials : int
            Number of trials.
        start : int
            Index of the first.
        """
        return [self.trial(j) for j in range(start, start + n_trials)]


def _synthetic_sequence(rng: np.random.Generator, n: int, sigma: float, pp: float) -> np.ndarray:
    """Zero-mean sequence with standard deviation ``sigma`` and peak-to-peak ``pp`` exactly."""
    x = rng.standard_normal(n)
    x -= x.mean()
    x *= sigma / x.std()
    if pp <= 0:
        return x
    # Stretch the two extremes to the requested peak-to-peak, then restore the
    # sigma by rescaling the interior; a few rounds converge to both.
    for _ in range(50):
        i_max, i_min = int(np.argmax(x)), int(np.argmin(x))
        c = 0.5 * (x[i_max] + x[i_min])
        x[i_max], x[i_min] = c + pp / 2, c - pp / 2
        x -= x.mean()
        inner = np.ones(n, dtype=bool)
        inner[[i_max, i_min]] = False
        ext_var = (x[i_max] ** 2 + x[i_min] ** 2)
        need = sigma**2 * n - ext_var
        cur = float(np.sum(x[inner] ** 2))
        if need <= 0 or cur <= 0:
            break
        x[inner] *= np.sqrt(need / cur)
        if abs(x.std() - sigma) < 1e-12 * sigma and abs(np.ptp(x) - pp) < 1e-12 * pp:
            break
    return x
