"""Design once: the campaign's scenario, variants, cases and runs from a pipeline context.

:func:`build_campaign` reads the results of the design stages that ran
(``plant``; ``dob`` for the DOB variants; ``trajectory``, ``spiral`` and
``ilc`` are reused when present, else rebuilt from their tables), builds a
user's controllers from their ``[[campaign.controllers]]`` tables
(:mod:`designer.campaign.controllers`) and returns
a :class:`CampaignPlan`: the payload shared by every run and the run list.
The variants' feedforward and learning filters are designed here, once; the
runs only simulate.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from designer.campaign.controllers import controller_digest, controller_variant
from designer.errors import SpecError
from designer.synthesis.ilc.design import design_ilc
from designer.synthesis.ilc.loops import IlcLoops, tu_zpk
from designer.synthesis.zpet import zpet_for_loop

__all__ = ["CampaignPlan", "build_campaign", "scenario_for", "zpet_ilc_variant", "campaign_key"]


@dataclass(frozen=True, kw_only=True)
class CampaignPlan:
    """A campaign ready to execute.

    Parameters
    ----------
    payload : CampaignPayload
        Scenario, variants, cases.
    runs : tuple of RunDescriptor
        Every run, canonical order.
    seeds : tuple of int
        Disturbance seeds.
    notes : tuple of str
        Design facts for the report (cutoffs of redesigned Q filters, ...).
    q_cutoffs_hz : dict
        Q cutoff [Hz] of every DOB variant (deployed or redesigned for a margin).
    """

    payload: object
    runs: tuple
    seeds: tuple
    notes: tuple = ()
    q_cutoffs_hz: dict = field(default_factory=dict)


def campaign_key(problem) -> str:
    """SHA-256 identifying a campaign's results: the normalised problem without execution-only keys.

    Leaves out ``description``, ``stages``, ``[report]`` and
    ``campaign.results_dir`` / ``campaign.resume``, which change where or how
    the results are shown, not what they are; adds the SHA-256 of every
    coefficient file a scored user controller reads (its content, not only
    its path, decides the results).

    Parameters
    ----------
    problem : Problem
        The validated problem.
    """
    import hashlib

    from designer.problem.spec import canonical_json

    norm = problem.normalized()
    for k in ("description", "stages", "report"):
        norm.pop(k, None)
    camp = dict(norm.get("campaign", {}))
    for k in ("results_dir", "resume"):
        camp.pop(k, None)
    spec = problem.section("campaign")
    digests = {c.name: controller_digest(c, problem.base_dir) for c in spec.controllers
               if c.name in spec.variants and c.coefficients_json}
    if digests:
        camp["coefficient_file_sha256"] = digests
    norm["campaign"] = camp
    return hashlib.sha256(canonical_json(norm).encode()).hexdigest()


def scenario_for(problem, spec, trajectory=None):
    """The :class:`~designer.campaign.runs.Scenario` of a problem's ``[campaign]`` table.

    Parameters
    ----------
    problem : Problem
        The problem (sampling, ``[disturbances]``, ``[trajectory]``).
    spec : CampaignSpec
        The ``[campaign]`` table.
    trajectory : Trajectory, optional
        The ``trajectory`` stage's result (built from the table if absent).
    """
    from designer.analysis.nss_score import drop_samples
    from designer.campaign.runs import Scenario

    ts = problem.ts_s
    dist = problem.section("disturbances")
    base = str(problem.base_dir)
    if spec.scenario == "nss_score":
        n_drop = drop_samples(spec.drop_s, ts)
        return Scenario(kind="nss_score", ts_s=ts, disturbances=dist,
                        n_samples=n_drop + spec.revolutions * dist.sectors, n_drop=n_drop, sectors=dist.sectors,
                        base_dir=base)
    if trajectory is None:
        from designer.trajectory.spiral import build_trajectory

        trajectory = build_trajectory(problem.section("trajectory"), ts)
    preroll_s = float(getattr(problem.section("spiral"), "preroll_s", 0.0))  # as the spiral stage starts its trials
    return Scenario(kind="spiral", ts_s=ts, disturbances=dist, n_samples=trajectory.n_samples,
                    reference_track=trajectory.pos_track, writing_mask=trajectory.writing_mask,
                    ilc_trials=spec.ilc_trials, sectors=dist.sectors, base_dir=base,
                    preroll_samples=int(round(preroll_s / ts)))


def zpet_ilc_variant(base, ctx, spec):
    """Learning variant ``<base>+zpet_ilc``: ZPET-ILC (report 4.2) on a DOB loop.

    ``Q_ILC`` is the ``ilc`` stage's when that stage ran (optimised and
    certified there for the shaped loop), the same for every loop. ``L`` is
    the ``ilc`` stage's for the shaped loop when that stage ran. Otherwise the
    variant has its own design, not certified (its plant cases are not at
    hand: :func:`~designer.synthesis.ilc.design.design_ilc` with
    ``certify=False``): ``L`` as ``[ilc] learning_model`` says for the loop's
    own closed loop (ZPET of the full nominal-plant loop, the feedforward's
    ZPET of eq. 3.28's nominal loop, or the loop's two-sided stable inverse)
    and ``Q_ILC`` of eq. 4.12 with ``[ilc] q_betas``. ``learning_model =
    "robust_fir"`` and ``"robust_fit"`` are designs over the plant cases;
    without the ``ilc`` stage the variant then learns with the ZPET of its
    full loop (its description says so).

    Parameters
    ----------
    base : LearningBase
        The DOB loop variant, its controller and its ZPET design.
    ctx : RunContext
        Pipeline context.
    spec : CampaignSpec
        The ``[campaign]`` table (update law, trials).
    """
    from designer.campaign.variants import LearningDesign, Variant

    v = base.variant
    if base.zpet is None:
        raise SpecError(f"variant '{v.variant_id}' has no ZPET feedforward to learn with", key="campaign.learning")
    pss = ctx.data("plant").discrete.ss
    ispec = ctx.problem.section("ilc")
    ilc = ctx.data("ilc") if "ilc" in ctx.results else None
    model = ispec.learning_model
    if model in ("robust_fir", "robust_fit"):  # designs over the plant cases: without them, the ZPET of the full loop
        ispec, model = replace(ispec, learning_model="full"), "full"
    own = None
    if ilc is None or v.variant_id != "shaped":
        full = tu_zpk(pss, base.controller.ss()) if model != "nominal" else None
        loops = IlcLoops(ts_s=ctx.ts_s, closed=full, feedforward_zpet=base.zpet.zpet)
        own = design_ilc(ispec, loops, zpet_spec=ctx.problem.section("zpet"), certify=False)
    if own is None:
        learning, src = ilc.learning, "L of the ilc stage"
    else:
        learning = own.learning
        src = {"full": "L = ZPET of the full nominal-plant loop", "nominal": "L = the feedforward's ZPET",
               "inverse": "L = two-sided stable inverse of the full nominal-plant loop"}[model]
    if ilc is not None:
        q, src = ilc.q, src + ", Q_ILC of the ilc stage"
    else:
        q = own.q
        src += f", Q_ILC of eq. 4.12 with b = {list(ispec.q_betas)}"
    lrn = LearningDesign(method=spec.ilc_method, learning=learning, q=q, model_plant=pss)
    return Variant(variant_id=f"{v.variant_id}+zpet_ilc", evaluator="loop", design=replace(v.design, learning=lrn),
                   description=f"{v.description}; ZPET-ILC ({spec.ilc_method}; {src}), {spec.ilc_trials} trials")


def build_campaign(ctx) -> CampaignPlan:
    """Design every variant once and list the runs (module doc).

    Parameters
    ----------
    ctx : RunContext
        Pipeline context after the design stages.

    Raises
    ------
    SpecError
        For a variant whose design stage did not run, or a variant that does
        not fit the scenario.
    """
    from designer.campaign.cases import campaign_cases
    from designer.campaign.runs import CampaignPayload, build_runs, disturbance_seeds
    from designer.campaign.variants import (
        LearningBase,
        Variant,
        dob_loop,
        example_loop,
        learning_builder,
        q_margin_controller,
    )

    prob = ctx.problem
    spec = prob.section("campaign")
    plant = ctx.data("plant")
    if not plant.has_model:
        raise SpecError("a campaign needs a plant model (FRD data alone cannot be simulated)", key="plant")
    ts = prob.ts_s
    tr = ctx.data("trajectory") if "trajectory" in ctx.results else None
    scenario = scenario_for(prob, spec, tr)
    cases = campaign_cases(spec, plant, prob.section("plant"), prob.seed)
    notes: list[str] = []
    dob = None
    if any(v in ("shaped", "standard") for v in spec.variants):
        if "dob" not in ctx.results:
            raise SpecError("variants 'shaped'/'standard' need the dob stage: add \"dob\" to stages",
                            key="campaign.variants")
        dob = ctx.data("dob")
    if "example" in spec.variants and scenario.kind != "nss_score":
        raise SpecError("the NSS example loop is a track-following loop: use it with scenario = \"nss_score\"",
                        key="campaign.variants")
    zspec = prob.section("zpet")
    spiral = ctx.data("spiral") if "spiral" in ctx.results else None
    variants: list = []
    learn_bases: list = []
    cutoffs: dict[str, float] = {}
    own = {c.name: c for c in spec.controllers}
    for name in spec.variants:
        if name in own:
            variants.append(controller_variant(own[name], ts, prob.base_dir))
            continue
        if name == "example":
            variants.append(Variant(
                variant_id="example", evaluator="loop", design=example_loop(ts),
                description="NSS benchmark example: PID at Ts + 4 notches at Ts/2 (multirate hold)"))
            continue
        ctrl = getattr(dob, name)
        ctrls = [(name, ctrl, f"designed {name} DOB loop (dob stage)")]
        cutoffs[name] = float(getattr(dob, f"{name}_q_cutoff_hz"))
        if spec.q_margins:
            design_plants = [c for _, c in plant.case_models()] or [plant.discrete]
            for m in spec.q_margins:
                c2, fc = q_margin_controller(ctrl, design_plants, m, prob.section("dob"))
                vid = f"{name}-qm{m:g}"
                cutoffs[vid] = fc
                ctrls.append((vid, c2, f"{name} DOB with Q redesigned for margin {m:g} (cutoff {fc:.0f} Hz)"))
                notes.append(f"{vid}: Q cutoff {fc:.1f} Hz for small-gain margin {m:g} over "
                             f"{len(design_plants)} design plants (deployed {name}: "
                             f"{getattr(dob, name + '_q_cutoff_hz'):.1f} Hz)")
        for vid, c, desc in ctrls:
            zp = None
            if scenario.kind == "spiral":
                if spiral is not None and vid in ("shaped", "standard"):
                    zp = getattr(spiral, f"zpet_{vid}")
                else:
                    zp = zpet_for_loop(c, zspec, plant.discrete.ss)
                u1 = zp.apply(scenario.reference_track)
                loop = dob_loop(c, u1)
                desc += ", ZPET feedforward"
            else:
                loop = dob_loop(c)
            v = Variant(variant_id=vid, evaluator="loop", design=loop, description=desc)
            variants.append(v)
            learn_bases.append(LearningBase(variant=v, controller=c, zpet=zp))
    for law in spec.learning:
        build = learning_builder(law)
        variants += [build(b, ctx, spec) for b in learn_bases]
    seeds = disturbance_seeds(prob.seed, spec.seeds)
    payload = CampaignPayload(scenario=scenario, variants=tuple(variants), cases=cases)
    runs = build_runs([v.variant_id for v in variants], [c.case_id for c in cases], seeds, spec.sampling,
                      spec.samples, prob.seed)
    return CampaignPlan(payload=payload, runs=tuple(runs), seeds=seeds, notes=tuple(notes), q_cutoffs_hz=cutoffs)
