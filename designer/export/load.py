"""Load a run's ``coefficients.json`` back into Python: filters, plant set, controllers and closed loops.

``designer.load(path)`` (this module's :func:`load`, re-exported lazily by
the top-level package) reads the file a ``designer run`` wrote and returns a
:class:`LoadedDesign`:

* ``filters``: every filter record (``"dob.shaped.pd"``, ``"ilc.learning"``,
  ...) as a :class:`LoadedFilter`: the designer object (``Zpk``, ``Sos``,
  ``Fir``, ``Noncausal``), its python-control ``TransferFunction``, its scipy
  SOS array, units and description;
* ``plants``: the plant and its perturbed set, rebuilt from the problem the
  file echoes (the catalogue is deterministic, so the models are the run's);
* ``controllers``: the DOB controllers of the file (``shaped``, the deployed
  one; ``standard`` too in a file that carries that record) rebuilt from
  their exported filters (``Q G_ni^-1`` exactly as exported);
* ``closed_loops``: per controller and plant case, the closed loop
  (inputs ``r, w, d, n``; outputs ``y, m, i``), a :class:`StateSpace` with
  ``to_control()``.

The fixed-point records under ``export`` are not filters of the design and
are not loaded (their exact float equivalents are the ``f32`` / ``fixed``
variants' ``equivalent``; see :mod:`designer.export.quantize`).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import scipy.signal as sig

from designer.errors import SpecError
from designer.export.coefficients import filter_from_record
from designer.lti.convert import to_sos
from designer.lti.loop import closed_loop
from designer.lti.noncausal import Fir, Noncausal
from designer.lti.sos import Sos
from designer.lti.statespace import StateSpace
from designer.lti.zpk import Zpk
from designer.plants.spec import ModeSpec, PlantModel, PlantSpec, build_plant
from designer.synthesis.dob.controller import DobController, NominalModel

__all__ = ["LoadedFilter", "LoadedDesign", "load", "scipy_sos"]


def scipy_sos(system: Zpk | Sos | Fir | Noncausal) -> np.ndarray | None:
    """The causal sections as a scipy SOS array ``(n, 6)`` (delay and preview not included), or None.

    ``None`` for a continuous ``Zpk``, and for an FIR whose factorisation into
    sections does not reproduce its taps' frequency response to ``1e-9`` of its
    peak and its taps as the cascade's impulse response to ``1e-9`` of the
    largest tap (a long FIR's zeros are ill-conditioned): filter such an FIR with its taps,
    ``scipy.signal.lfilter(taps, 1.0, x)``. The delay (``Sos.delay_samples``)
    and the preview (``Noncausal.preview_samples``) are separate integers.

    Parameters
    ----------
    system : Zpk, Sos, Fir or Noncausal
        A designed filter.
    """
    if isinstance(system, Noncausal):
        return scipy_sos(system.causal)
    if isinstance(system, Zpk):
        return None if system.ts_s is None else np.array(to_sos(system).sections)
    if isinstance(system, Sos):
        return np.array(system.sections)
    return _fir_sos(np.asarray(system.taps, float))


def _fir_sos(taps: np.ndarray) -> np.ndarray | None:
    # tf2sos drops leading taps within an absolute 1e-8 of zero (BadCoefficients warning):
    # factored at unit peak tap that drops only taps below 1e-8 of the peak; the result is
    # kept only if its response is the taps' (checked on a grid finer than the taps)
    g = float(np.max(np.abs(taps))) or 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sig.BadCoefficients)
        sos = sig.tf2sos(taps / g, np.r_[1.0, np.zeros(taps.size - 1)])
    sos[0, :3] *= g
    w = np.linspace(0.0, np.pi, 8 * taps.size + 8)
    h_taps = sig.freqz(taps, 1.0, worN=w)[1]
    h_sos = sig.sosfreqz(sos, worN=w)[1]
    ok = np.max(np.abs(h_sos - h_taps)) <= 1e-9 * max(float(np.max(np.abs(h_taps))), 1e-300)
    # and in time: the cascade's impulse response is the taps (a product of sections can match in frequency
    # while the sections' intermediate signals grow so large that their rounding swamps the output)
    impulse = np.zeros(taps.size)
    impulse[0] = 1.0
    ok = ok and np.max(np.abs(sig.sosfilt(sos, impulse) - taps)) <= 1e-9 * g
    return sos if ok else None


@dataclass(frozen=True, kw_only=True)
class LoadedFilter:
    """One filter of ``coefficients.json``.

    Parameters
    ----------
    name : str
        Its path in the file, dotted (``"dob.shaped.pd"``).
    system : Zpk, Sos, Fir or Noncausal
        The filter as a designer object.
    control : control.TransferFunction or None
        The python-control transfer function (``dt`` = the sample time, 0 if
        continuous; a preview makes it improper); ``None`` for a two-sided filter.
    sos : numpy.ndarray or None
        Causal sections for ``scipy.signal.sosfilt`` (see :func:`scipy_sos`;
        ``None`` for a long FIR: filter with its taps).
    input_unit, output_unit, description : str
        As the record states.
    """

    name: str
    system: Zpk | Sos | Fir | Noncausal
    control: Any = field(repr=False, compare=False)
    sos: np.ndarray | None = field(repr=False, compare=False)
    input_unit: str = ""
    output_unit: str = ""
    description: str = ""

    @property
    def ts_s(self) -> float | None:
        """Sample time [s] (``None``: continuous)."""
        return self.system.ts_s

    @property
    def preview_samples(self) -> int:
        """Advance [samples] (0 for a causal filter)."""
        return int(getattr(self.system, "preview_samples", 0))

    @property
    def delay_samples(self) -> int:
        """Pure delay after the sections [samples]."""
        causal = self.system.causal if isinstance(self.system, Noncausal) else self.system
        return int(getattr(causal, "delay_samples", 0))


@dataclass(frozen=True, kw_only=True)
class LoadedDesign:
    """What :func:`load` returns (module doc).

    Parameters
    ----------
    path : str
        The file read.
    problem : dict
        The normalised problem the file echoes.
    problem_hash : str
        Its SHA-256.
    ts_s : float
        Servo sample time [s].
    filters : dict
        ``{dotted name: LoadedFilter}``.
    plants : PlantModel or None
        Plant and perturbed set (``None`` when the problem's plant cannot be
        rebuilt here, e.g. its FRD file is not beside the coefficients).
    controllers : dict
        ``{"shaped" | "standard": DobController}`` of the DOB records present.
    closed_loops : dict
        ``{controller: {case id: StateSpace}}``.
    verified : bool or None
        Whether the run's deployed design was verified (``None`` if the file does not say).
    """

    path: str
    problem: Mapping[str, Any]
    problem_hash: str
    ts_s: float
    filters: Mapping[str, LoadedFilter]
    plants: PlantModel | None = field(default=None, repr=False)
    controllers: Mapping[str, DobController] = field(default_factory=dict, repr=False)
    closed_loops: Mapping[str, Mapping[str, StateSpace]] = field(default_factory=dict, repr=False)
    verified: bool | None = None

    def filter(self, name: str) -> LoadedFilter:
        """The filter ``name`` (dotted path), with the valid names in the error.

        Parameters
        ----------
        name : str
            E.g. ``"dob.shaped.pd"``.
        """
        if name not in self.filters:
            raise KeyError(f"no filter '{name}' in {self.path}; filters: {sorted(self.filters)}")
        return self.filters[name]


def _walk(tree: Any, path: tuple[str, ...] = ()) -> list[tuple[str, dict]]:
    """``(dotted path, record)`` of every filter record under ``tree`` (records are not descended into)."""
    if not isinstance(tree, Mapping):
        return []
    if tree.get("form") in ("zpk", "sos", "fir") and "ts_s" in tree:
        return [(".".join(path), dict(tree))]
    out = []
    for key in sorted(tree):
        out += _walk(tree[key], path + (str(key),))
    return out


def _loaded(name: str, rec: Mapping[str, Any]) -> LoadedFilter:
    system = filter_from_record(rec)
    two_sided = isinstance(system, Noncausal) and system.anticausal is not None
    units = rec.get("units", {})
    return LoadedFilter(name=name, system=system, control=None if two_sided else system.to_control(),
                        sos=scipy_sos(system), input_unit=str(units.get("input", "")),
                        output_unit=str(units.get("output", "")), description=str(rec.get("description", "")))


def _plant_spec(table: Mapping[str, Any]) -> PlantSpec:
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in table.items() if k != "modes"}
    modes = tuple(ModeSpec(**m) for m in table.get("modes", []))
    return PlantSpec(**kw, modes=modes)


def _plants(problem: Mapping[str, Any], ts_s: float, base_dir: Path) -> PlantModel | None:
    table = problem.get("plant")
    if not isinstance(table, Mapping):
        return None
    try:
        return build_plant(_plant_spec(table), ts_s, base_dir)
    except (SpecError, OSError):
        return None  # e.g. an FRD file that is not beside the coefficients: filters still load


def _controller(label: str, recs: Mapping[str, Any]) -> DobController | None:
    p = f"dob.{label}."
    need = ("pd", "q", "gni")
    if not all(p + k in recs for k in need):
        return None
    gni = recs[p + "gni"].system
    ts = gni.ts_s
    # G_ni = K0 Ts^2 (1 + z^-1) / (2 (1 - z^-1)^2) for the sampled double integrator (eq. 3.27).
    nominal = NominalModel(gni=gni, delay_total=int(recs[p + "delay_total_samples"]),
                           delay_added=int(recs[p + "delay_added_samples"]), k0=2.0 * gni.gain / ts ** 2)
    return DobController(pd=recs[p + "pd"].system, q=recs[p + "q"].system, nominal=nominal,
                         shaping=recs[p + "shaping"].system if p + "shaping" in recs else None,
                         notch=recs[p + "notch"].system if p + "notch" in recs else None, label=label,
                         q_gni_inv_filter=recs[p + "q_gni_inv"].system if p + "q_gni_inv" in recs else None)


def _controllers(data: Mapping[str, Any], filters: Mapping[str, LoadedFilter]) -> dict[str, DobController]:
    out = {}
    for label in ("shaped", "standard"):
        rec = data.get("dob", {}).get(label) if isinstance(data.get("dob"), Mapping) else None
        if not isinstance(rec, Mapping) or "delay_total_samples" not in rec:
            continue
        scalars = {f"dob.{label}.delay_total_samples": int(rec["delay_total_samples"]),
                   f"dob.{label}.delay_added_samples": int(rec.get("delay_added_samples", 0))}
        c = _controller(label, {**filters, **scalars})
        if c is not None:
            out[label] = c
    return out


def load(path: str | Path) -> LoadedDesign:
    """Read a run's ``coefficients.json`` (module doc).

    Parameters
    ----------
    path : str or Path
        The file (or the run's output directory holding it).

    Returns
    -------
    LoadedDesign
        Filters (designer, python-control and scipy forms), plant set, controllers and closed loops.

    Raises
    ------
    SpecError
        If the file is missing or is not a designer coefficient file.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "coefficients.json"
    if not p.is_file():
        raise SpecError(f"no coefficient file at {p}")
    data = json.loads(p.read_text())
    if not isinstance(data, dict) or "problem" not in data or "ts_s" not in data:
        raise SpecError(f"{p} is not a designer coefficients.json (no 'problem' and 'ts_s')")
    filters = {name: _loaded(name, rec) for name, rec in _walk({k: v for k, v in data.items()
                                                                 if k not in ("export", "problem")})}
    ts = float(data["ts_s"])
    plants = _plants(data["problem"], ts, p.parent)
    ctrls = _controllers(data, filters)
    loops: dict[str, dict[str, StateSpace]] = {}
    if plants is not None:
        cases = plants.case_models() or ([(plants.name, plants.discrete)] if plants.discrete else [])
        loops = {label: {cid: closed_loop(dp.ss, c.ss()) for cid, dp in cases} for label, c in ctrls.items()}
    verified = data.get("verified")
    return LoadedDesign(path=str(p), problem=data["problem"], problem_hash=str(data.get("problem_hash", "")),
                        ts_s=ts, filters=filters, plants=plants, controllers=ctrls, closed_loops=loops,
                        verified=None if verified is None else bool(verified))
