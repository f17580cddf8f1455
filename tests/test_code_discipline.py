"""Package discipline: a light import, and numpydoc docstrings on the public API (python-control style)."""

import importlib
import inspect
import pkgutil
import re
import subprocess
import sys


import designer

HEAVY = ("casadi", "cvxpy", "clarabel", "numba", "matplotlib", "dask", "control")


def test_import_is_light():
    code = ("import sys, designer, designer.lti, designer.plants, designer.problem.load, designer.trajectory; "
            f"print([m for m in {HEAVY!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]", f"heavy modules imported by 'import designer': {out}"


def _public_modules():
    for info in pkgutil.walk_packages(designer.__path__, "designer."):
        name = info.name
        if any(part.startswith("_") for part in name.split(".")[1:]):
            continue
        yield importlib.import_module(name)


def _public_callables():
    seen = set()
    for mod in _public_modules():
        names = getattr(mod, "__all__", None)
        if names is None:
            continue
        for n in names:
            obj = getattr(mod, n, None)
            if obj is None or id(obj) in seen or not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if getattr(obj, "__module__", "").split(".")[0] != "designer":
                continue
            seen.add(id(obj))
            yield f"{obj.__module__}.{obj.__qualname__}", obj


def test_public_api_has_docstrings():
    missing = [name for name, obj in _public_callables() if not (inspect.getdoc(obj) or "").strip()]
    assert not missing, f"public objects without a docstring: {missing}"


def test_public_functions_document_their_parameters():
    bad = []
    for name, obj in _public_callables():
        if not inspect.isfunction(obj):
            continue
        params = [p for p in inspect.signature(obj).parameters.values()
                  if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and p.name not in ("self", "cls")]
        if not params:
            continue
        doc = inspect.getdoc(obj) or ""
        if "Parameters" not in doc:
            bad.append(f"{name}: no Parameters section")
            continue
        section = doc.split("Parameters", 1)[1]
        for p in params:
            if not re.search(rf"(^|\n|, ){re.escape(p.name)}\b", section):
                bad.append(f"{name}: parameter '{p.name}' undocumented")
    assert not bad, "\n".join(bad)
