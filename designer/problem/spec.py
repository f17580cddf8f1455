"""The validated problem record and the registry of problem-file tables.

A problem file is TOML with top-level keys ``schema``, ``kind``, ``name``,
``description``, ``seed``, ``stages`` and one table per concern. Each table is
the spec dataclass of the module that uses it (registered in
:data:`SECTIONS`), so every key of a problem file is also a keyword argument
of a Python call.
"""

from __future__ import annotations

import hashlib
import importlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

from designer.errors import SpecError
from designer.problem.fields import check_params, param, to_table

__all__ = ["SamplingSpec", "Problem", "SECTIONS", "KINDS", "section_class", "canonical_json"]


@dataclass(frozen=True)
class SamplingSpec:
    """Servo sampling: 7200 rpm x 220 sectors = 26 400 Hz (Table 3.1)."""

    fs_hz: float = param(26400.0, doc="servo (PES) sampling frequency", unit="Hz", gt=0)

    def __post_init__(self):
        check_params(self)

    @property
    def ts_s(self) -> float:
        """Sample time [s]."""
        return 1.0 / self.fs_hz

    @property
    def nyquist_hz(self) -> float:
        """Nyquist frequency [Hz]."""
        return 0.5 * self.fs_hz


#: Problem-file table -> "module:SpecClass". Modules are imported on demand.
SECTIONS: dict[str, str] = {
    "sampling": "designer.problem.spec:SamplingSpec",
    "plant": "designer.plants.spec:PlantSpec",
    "trajectory": "designer.trajectory.spiral:TrajectorySpec",
    "disturbances": "designer.disturbances.nss:DisturbanceSpec",
    "report": "designer.report.spec:ReportSpec",
    "shaping": "designer.synthesis.shaping:ShapingSpec",
    "dob": "designer.synthesis.q_cutoff:DobSpec",
    "dob_joint": "designer.synthesis.structure_spec:DobJointSpec",
    "loop": "designer.synthesis.pd_design:LoopSpec",
    "zpet": "designer.synthesis.zpet:ZpetSpec",
    "spiral": "designer.pipeline.stages.spiral:SpiralSpec",
    "ilc": "designer.synthesis.ilc:IlcSpec",
    "noilc": "designer.synthesis.noilc.spec:NoilcSpec",
    "robust_ilc": "designer.pipeline.stages.robust_ilc:RobustIlcSpec",
    "compare": "designer.pipeline.stages.noilc_compare:CompareSpec",
    "export": "designer.export.spec:ExportSpec",
    "campaign": "designer.campaign.spec:CampaignSpec",
}

#: Problem kinds and the stages they run by default (in order).
KINDS: dict[str, tuple[str, ...]] = {
    "spiral_study": ("plant", "dob", "trajectory", "disturbances", "spiral", "ilc", "robust_ilc", "noilc_compare",
                     "export"),
    "plant_study": ("plant", "dob", "export"),
    "ilc_compare": ("plant", "dob", "trajectory", "disturbances", "spiral", "ilc", "noilc_compare", "export"),
    "campaign": ("plant", "dob", "trajectory", "disturbances", "campaign", "export"),
}

#: Keys whose frequencies may lie above Nyquist (physical plant modes).
_NYQUIST_EXEMPT_SECTIONS = {"plant", "sampling"}


def section_class(name: str):
    """The spec class registered for table ``name``.

    Parameters
    ----------
    name : str
        Table name (a key of :data:`SECTIONS`).
    """
    target = SECTIONS[name]
    mod, cls = target.split(":")
    return getattr(importlib.import_module(mod), cls)


def canonical_json(obj) -> str:
    """Deterministic JSON (sorted keys, round-trip floats, no whitespace variance).

    Parameters
    ----------
    obj : object
        JSON-serialisable data.
    """
    return json.dumps(obj, sort_keys=True, indent=2, ensure_ascii=True, allow_nan=False) + "\n"


@dataclass(frozen=True)
class Problem:
    """A validated design problem.

    Parameters
    ----------
    name : str
        Problem name (output directory ``reports/<name>/`` by default).
    kind : str
        One of :data:`KINDS`.
    sections : Mapping[str, object]
        Spec record per table (defaults filled for absent tables on access).
    seed : int
        Base seed of every random stream.
    stages : tuple of str
        Stages to run, in order.
    description : str
        Free text shown in the report.
    file : str
        Source file (empty for problems built in Python).
    schema : int
        Problem-file schema version.
    """

    name: str
    kind: str
    sections: Mapping[str, object]
    seed: int = 0
    stages: tuple[str, ...] = ()
    description: str = ""
    file: str = field(default="", compare=False)
    schema: int = 1

    def __post_init__(self):
        if self.kind not in KINDS:
            raise SpecError(f"unknown kind '{self.kind}'; valid: {sorted(KINDS)}", file=self.file or None, key="kind")
        object.__setattr__(self, "sections", MappingProxyType(dict(self.sections)))
        if not self.stages:
            object.__setattr__(self, "stages", KINDS[self.kind])

    @property
    def base_dir(self) -> Path:
        """Directory of the problem file (relative paths resolve against it)."""
        return Path(self.file).resolve().parent if self.file else Path.cwd()

    def section(self, name: str):
        """Spec record of table ``name`` (its defaults if the file has no such table)."""
        if name not in SECTIONS:
            raise SpecError(f"no problem-file table '{name}'")
        if name in self.sections:
            return self.sections[name]
        return section_class(name)()

    def has_section(self, name: str) -> bool:
        """True if the problem file gives table ``name``."""
        return name in self.sections

    @property
    def sampling(self) -> SamplingSpec:
        """Sampling spec."""
        return self.section("sampling")

    @property
    def ts_s(self) -> float:
        """Servo sample time [s]."""
        return self.sampling.ts_s

    def normalized(self) -> dict:
        """The problem with every default filled in (what the outputs echo)."""
        secs = {}
        for name in sorted(set(self.sections) | {"sampling"}):
            secs[name] = to_table(self.section(name))
        return {
            "schema": self.schema, "kind": self.kind, "name": self.name, "description": self.description,
            "seed": self.seed, "stages": list(self.stages), **secs,
        }

    def hash(self) -> str:
        """SHA-256 of the canonical JSON of :meth:`normalized`."""
        return hashlib.sha256(canonical_json(_jsonable(self.normalized())).encode()).hexdigest()


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj
