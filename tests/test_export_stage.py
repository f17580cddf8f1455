"""Pipeline stage ``export`` (designer.pipeline.stages.export), fed by a stand-in design stage."""

from __future__ import annotations

import json
from dataclasses import dataclass

import pytest

from designer.errors import DesignerError
from designer.pipeline.context import RunContext
from designer.pipeline.outputs import StageOutput
from designer.report.blocks import Certificate, Figure, Table
from designer.pipeline.registry import STAGES, resolve_order
from designer.pipeline.runner import RunResult, Verdict, write_outputs
from designer.pipeline.registry import problem_from_dict
from designer.pipeline.registry import KINDS
from test_export_filters import dob_filters


@dataclass(frozen=True)
class _Design:
    """What a synthesis stage's data looks like to the export stage."""

    filters: dict

    def export_filters(self) -> dict:
        return dict(self.filters)


def _problem(export: dict | None = None):
    data = {"schema": 1, "kind": "plant_study", "name": "export_test", "stages": ["export"]}
    if export is not None:
        data["export"] = export
    return problem_from_dict(data)


def _run(filters: dict, export: dict | None = None, stage: str = "dob"):
    from designer.pipeline.stages import export as export_stage

    prob = _problem(export)
    ctx = RunContext(problem=prob)
    ctx.results[stage] = StageOutput(data=_Design(filters))
    out = export_stage.run(ctx)
    out = export_stage.finalize(ctx, out, Verdict(certificates=tuple(out.certificates)))  # as the runner does
    ctx.results["export"] = out
    return prob, ctx, out


def test_registered_last_and_in_every_kind():
    assert list(STAGES)[-1] == "export"
    assert all(stages[-1] == "export" for stages in KINDS.values())
    assert resolve_order(["export"]) == ["export"]


def test_stage_exports_collected_filters(tmp_path):
    prob, ctx, out = _run(dob_filters())
    names = sorted(f"dob_{k}" for k in dob_filters())
    header = out.files["coefficients.h"].decode("ascii")
    assert all(f"/* ---- {n}:" in header for n in names)
    assert f"problem hash (SHA-256 of the normalised problem): {prob.hash()}" in header
    assert "#define DESIGNER_EXPORT_VERIFIED 1" in header
    assert sorted(out.coefficients["export"]["filters"]) == names
    rec = out.coefficients["export"]["filters"]["dob_q"]["fixed"]
    assert rec["form"] == "sos_cmsis_df1_q31" and rec["order"] == ["b0", "b1", "b2", "-a1", "-a2"]
    # Two certificates (f32, q31) per filter, all passing with the default tolerances.
    assert len(out.certificates) == 2 * len(names) and all(c.passed for c in out.certificates)
    assert all(isinstance(c, Certificate) for c in out.certificates)
    blocks = out.section.blocks
    assert any(isinstance(b, Table) and len(b.rows) == 2 * len(names) for b in blocks)
    fig = [b for b in blocks if isinstance(b, Figure)]
    assert len(fig) == 1 and fig[0].png is None and b"<svg" in fig[0].svg
    assert out.summary["export"]["all_passed"] and out.summary["export"]["n_filters"] == len(names)
    assert out.data.passed
    # Through the runner's writer: the header file lands beside coefficients.json, and the JSON is valid.
    result = RunResult(problem=prob, order=["dob", "export"], outputs=dict(ctx.results),
                       timings_s={"dob": 0.0, "export": 0.0}, coefficients=out.coefficients)
    d = write_outputs(result, tmp_path / "run")
    assert (d / "coefficients.h").read_bytes() == out.files["coefficients.h"]
    assert json.loads((d / "coefficients.json").read_text())["export"]["word_length_bits"] == 32
    assert (d / "figures" / "export_quantized_responses.svg").is_file()
    assert "DSP export" in (d / "report.html").read_text()


def test_stage_output_is_byte_identical_across_runs():
    a = _run(dob_filters())[2]
    b = _run(dict(reversed(list(dob_filters().items()))))[2]
    assert a.files["coefficients.h"] == b.files["coefficients.h"]
    assert a.section.blocks[2].svg == b.section.blocks[2].svg


def test_failed_verification_is_reported_not_hidden():
    _, _, out = _run({"zphase": dob_filters()["zphase"]}, {"word_length_bits": 16})
    assert not out.summary["export"]["all_passed"]
    assert [c.passed for c in out.certificates] == [True, False]  # f32 passes, q15 misses the stopband nulls
    assert "#define DESIGNER_EXPORT_VERIFIED 0" in out.files["coefficients.h"].decode()
    assert "FAILED" in out.headline[0]


def test_no_filters_no_header():
    from designer.pipeline.stages import export as export_stage

    ctx = RunContext(problem=_problem())
    ctx.results["plant"] = StageOutput(data=object())
    out = export_stage.run(ctx)
    assert out.files == {} and out.summary == {"export": {"n_filters": 0}} and out.certificates == []


def test_attribute_provider_and_bad_provider():
    from designer.pipeline.stages.export import collect_filters

    class Attr:
        export_filters = {"n": dob_filters()["notch"]}

    class Bad:
        def export_filters(self):
            return [1, 2]

    assert list(collect_filters({"s": StageOutput(data=Attr())})) == ["s_n"]
    with pytest.raises(DesignerError, match="stage 'b'"):
        collect_filters({"b": StageOutput(data=Bad())})


def test_stage_writes_the_mat_file_and_a_header_with_headroom(tmp_path):
    import io

    import scipy.io

    prob, ctx, out = _run(dob_filters())
    mat = scipy.io.loadmat(io.BytesIO(out.files["coefficients.mat"]), squeeze_me=True, struct_as_record=False)
    assert mat["filters"].dob_q.Ts == 1 / 26400.0
    header = out.files["coefficients.h"].decode("ascii")
    assert "#define DOB_Q_Q31_AVAILABLE 1" in header and "#define DOB_Q_Q31_INPUT_RANGE_FS 0.25" in header
    assert "#define DOB_GNI_Q31_AVAILABLE 0" in header  # double integrator: no input range is safe
    assert set(out.data.headroom) == set(out.data.quantized)
    assert out.summary["export"]["filters"]["dob_q"]["header_fixed"]["in_header"]
    result = RunResult(problem=prob, order=["dob", "export"], outputs=dict(ctx.results),
                       timings_s={"dob": 0.0, "export": 0.0}, coefficients=out.coefficients)
    d = write_outputs(result, tmp_path / "run")
    assert (d / "coefficients.mat").read_bytes() == out.files["coefficients.mat"]
    assert _run(dob_filters())[2].files["coefficients.mat"] == out.files["coefficients.mat"]  # deterministic
