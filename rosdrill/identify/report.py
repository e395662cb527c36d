"""The calibration report: figures, markdown, JSON and the calibrated model, from a result."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

from rosdrill.identify.calibration import CalibrationResult
from rosdrill.identify.library import EFFECTS
from rosdrill.identify.mjcf import calibrated_mjcf, calibrated_toml

__all__ = ["public_report", "write_report"]


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    return buf.getvalue()


def _figures(result: CalibrationResult) -> dict[str, bytes]:
    """The report's figures, rendered in memory: name -> PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prob = result.problem
    hist = result.history
    assert prob is not None
    names: dict[str, bytes] = {}
    fig, axes = plt.subplots(2, 1, figsize=(9, 6))
    t = np.arange(len(hist[0].y_held))
    axes[0].plot(t, hist[0].y_held, "k", lw=0.6, label="measured torque (filtered)")
    axes[0].plot(
        t, hist[0].y_held - hist[0].residual_held, lw=0.6, label=f"nominal model ({hist[0].error_held:.2f} %)"
    )
    axes[0].plot(
        t, hist[-1].y_held - hist[-1].residual_held, lw=0.6, label=f"calibrated ({hist[-1].error_held:.2f} %)"
    )
    axes[0].legend(fontsize=8)
    axes[0].set_title("held-out data")
    axes[1].plot(t, hist[0].residual_held, lw=0.5, label="residual, nominal")
    axes[1].plot(t, hist[-1].residual_held, lw=0.5, label="residual, calibrated")
    axes[1].set_xlabel("decimated sample")
    axes[1].legend(fontsize=8)
    names["residual.png"] = _png(fig)
    plt.close(fig)
    # Evidence: residual of the model before each step against the added effect's signature.
    for k, step in enumerate(result.steps):
        if step["effect"] == "encoder_hysteresis" or step.get("action") == "removed" or k + 1 >= len(hist):
            continue
        before = hist[k]
        e = EFFECTS[step["effect"]]()
        sig_dec = prob.held.column(f"signature:{e.name}", e.signature(prob.held.sig), cache=True)[
            prob.held_sel
        ]
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        axes[0].plot(sig_dec, before.residual_held, ".", ms=1, alpha=0.4)
        axes[0].set_xlabel(f"signature: {e.doc_signature}")
        axes[0].set_ylabel("residual before this step")
        dt = prob.held.sig.dt * prob.held.decimation
        f, pxx = signal.welch(before.residual_held, fs=1 / dt, nperseg=min(512, len(before.residual_held)))
        f2, pxx2 = signal.welch(
            hist[k + 1].residual_held, fs=1 / dt, nperseg=min(512, len(before.residual_held))
        )
        axes[1].semilogy(f, pxx, label="before")
        axes[1].semilogy(f2, pxx2, label="after")
        axes[1].set_xlabel("Hz")
        axes[1].legend(fontsize=8)
        fig.suptitle(
            f"step {k + 1}: {step['effect']} (held-out error {before.error_held:.3f} % -> "
            f"{step['held_out_error']:.3f} %)"
        )
        names[f"step{k + 1}_{step['effect']}.png"] = _png(fig)
        plt.close(fig)
    return names


def _recording(result: CalibrationResult) -> bytes:
    """The calibration as a rerun recording (``calibration.rrd``), made in memory.

    On the held-out data, timeline ``held_out_time``: the measured torque, the model's
    torque before any step and after each, and the residual after each; the step and
    the effect it added in each entity's name; a text document listing the steps.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    prob = result.problem
    hist = result.history
    assert prob is not None
    rec = rr.RecordingStream("rosdrill-calibrate")
    memory = rec.memory_recording()
    dt = prob.held.sig.dt * prob.held.decimation
    t = np.arange(len(hist[0].y_held)) * dt
    idx = [rr.TimeColumn("held_out_time", duration=t)]
    unit = "N" if result.joint == "slide" else "N m"
    names = ["nominal"] + [
        f"step{k + 1}_{'removed_' if s.get('action') == 'removed' else ''}{s['effect']}"
        for k, s in enumerate(result.steps)
        if k + 1 < len(hist)
    ]
    rec.log(
        "torque/measured",
        rr.SeriesLines(names=f"measured ({unit}, filtered)", colors=[[0, 0, 0]]),
        static=True,
    )
    rr.send_columns(
        "torque/measured", indexes=idx, columns=rr.Scalars.columns(scalars=hist[0].y_held), recording=rec
    )
    for name, fit in zip(names, hist, strict=False):
        label = f"{name}: held-out error {fit.error_held:.3f} %"
        rec.log(f"torque/model/{name}", rr.SeriesLines(names=f"model, {label}"), static=True)
        rec.log(f"residual/{name}", rr.SeriesLines(names=f"residual, {label}"), static=True)
        rr.send_columns(
            f"torque/model/{name}",
            indexes=idx,
            columns=rr.Scalars.columns(scalars=fit.y_held - fit.residual_held),
            recording=rec,
        )
        rr.send_columns(
            f"residual/{name}",
            indexes=idx,
            columns=rr.Scalars.columns(scalars=fit.residual_held),
            recording=rec,
        )
    lines = [f"# Calibration of {result.run}", "", f"Metric: {result.metric}", ""]
    lines.append(f"- nominal ({', '.join(result.nominal)}): held-out error {hist[0].error_held:.3f} %")
    for k, step in enumerate(result.steps):
        ps = ", ".join(f"{p} = {v:.6g}" for p, v in step["parameters"].items())
        lines.append(f"- step {k + 1}: {step.get('action', 'added')} **{step['effect']}** ({ps})")
    rec.log("steps", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)
    rec.send_blueprint(
        rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(
                    rrb.TimeSeriesView(
                        origin="/torque", name=f"held-out torque ({unit}): measured and models"
                    ),
                    rrb.TimeSeriesView(origin="/residual", name=f"residual after each step ({unit})"),
                ),
                rrb.TextDocumentView(origin="/steps", name="steps"),
                column_shares=[3, 1],
            ),
            rrb.TimePanel(timeline="held_out_time"),
            collapse_panels=True,
        )
    )
    rec.flush()
    data = bytes(memory.drain_as_bytes())
    rec.disconnect()
    return data


def held_note(r: dict[str, Any]) -> str | None:
    """One line on the friction levels fitted below zero (``held_at_zero``), else None."""
    held = r.get("held_at_zero") or {}
    if not held:
        return None
    fitted = ", ".join(f"{k} = {v:.4g}" for k, v in held.items())
    return (
        f"fitted below zero, not a physical model: {fitted}; calibrated.xml and the simulated model "
        "hold it at 0 (on runs with many stops the drill sticks at each reversal, and the IDIM's "
        "Coulomb column takes that up with a level above the plant's)"
    )


def public_report(result: CalibrationResult) -> dict[str, Any]:
    """The JSON report: every figure of the result (not the fits and data behind them)."""
    return result.public()


def write_report(result: CalibrationResult, out: Path) -> list[Path]:
    """report.json, report.md, figures, calibration.rrd, calibrated.xml and (where the
    model was simulated) calibrated.toml into out, all or nothing.

    Every file is made in memory first (the MJCF is compiled, which refuses a fitted
    model that is not physical); only then is out created and the files renamed in.
    """
    from rosdrill.io.record import write_files_atomically

    xml = calibrated_mjcf(result)
    figs = _figures(result)
    toml = None
    if result.sim_effects is not None:
        ctrl = result.sim_controller
        toml = calibrated_toml(result, result.sim_effects, None if ctrl is None else (ctrl[0], ctrl[1]))
    pub = public_report(result)
    pub["figures"] = list(figs)
    files: dict[Path, str | bytes] = {
        out / "report.json": json.dumps(pub, indent=2, default=float) + "\n",
        out / "report.md": _markdown(pub),
        out / "calibrated.xml": xml,
        **({out / "calibrated.toml": toml} if toml is not None else {}),
        out / "calibration.rrd": _recording(result),
        **{out / name: data for name, data in figs.items()},
    }
    write_files_atomically(files, "--report")
    return list(files)


def _markdown(r: dict[str, Any]) -> str:
    lines = [
        f"# Calibration of {r['run']}",
        "",
        f"Metric: {r['metric']}.",
        "",
        f"- error before (nominal: {', '.join(r['nominal'])}): **{r['error_before']:.3f} %** held out, "
        f"{r['error_before_estimation']:.3f} % on the estimation data",
        f"- error after: **{r['error_after']:.3f} %** held out, {r['error_after_estimation']:.3f} % "
        "on the estimation data",
        f"- effects added, in order: {', '.join(r['effects_added']) or 'none'}",
        f"- criterion: {r['criterion']}",
        "",
        *(["## Cautions", "", *[f"- {c}" for c in r.get("cautions", [])], ""] if r.get("cautions") else []),
        "## Steps",
        "",
        "| step | effect | held-out torque error | relative drop (of what the step was judged on) | "
        "parameters |",
        "|---|---|---|---|---|",
    ]
    for i, s in enumerate(r["steps"], 1):
        ps = ", ".join(f"{k} = {v:.6g}" for k, v in s["parameters"].items())
        rd = s.get("relative_drop")
        if rd is None:
            drop = "not measured (no count mismatch before)"
        elif s["action"] == "removed":
            drop = f"removed: the error rises {100 * max(-rd, 0.0):.1f} % without it"
        else:
            drop = f"{100 * rd:.1f} %"
        if "as_pair_with" in s:
            drop += f" (added with {s['as_pair_with']}, as a pair: each passes once the other is in)"
        if "judged_on" in s:
            before, after = 100 * s["encoder_mismatch_before"], 100 * s["encoder_mismatch"]
            drop += f" ({s['judged_on']}: {before:.2f} % -> {after:.2f} %)"
        lines.append(f"| {i} | {s['effect']} | {s['held_out_error']:.3f} % | {drop} | {ps} |")
    lines += ["", "## Final parameters (SI)", "", "| parameter | value | std |", "|---|---|---|"]
    for k, v in r["parameters"].items():
        sd = r["uncertainty"].get(k)
        lines.append(f"| {k} | {v:.6g} | {'' if sd is None else f'{sd:.3g}'} |")
    note = held_note(r)
    if note:
        lines += ["", f"- {note}"]
    lines += [
        "",
        "## Candidates (held-out error at each step, %)",
        "",
        "| candidate | "
        + " | ".join(
            f"step {i + 1}" for i in range(max((len(v) for v in r["candidates"].values()), default=0))
        )
        + " |",
    ]
    lines.append("|---|" + "---|" * max((len(v) for v in r["candidates"].values()), default=0))
    for k, v in r["candidates"].items():
        lines.append(f"| {k} | " + " | ".join("-" if x is None else f"{x:.3f}" for x in v) + " |")
    r2 = r["residual_tests"]["predictable_r2"]
    # R^2 on held-out data is below 0 where the predictor fitted on the estimation
    # residual does worse than predicting nothing: that is "not predictable", not a share.
    predictable = (
        f"{100 * r2:.1f} % of it predictable from state and input"
        if r2 >= 0
        else "not predictable from state and input (a linear map fitted on the estimation residual "
        "does worse on the held-out data than predicting nothing)"
    )
    lines += [
        "",
        "## Residual",
        "",
        f"- white: {'yes' if r['residual_white'] else 'no'} (Ljung-Box p = "
        f"{r['residual_tests']['ljung_box_p_prewhitened']:.3g} after AR prewhitening; {predictable})",
        f"- unexplained: {r['unexplained'] or 'nothing: the residual is consistent with noise'}",
    ]
    if r["look_alike"]:
        lines += ["", "## Effects the data cannot tell apart", ""] + [f"- {x}" for x in r["look_alike"]]
    if r["encoder_mismatch_before"] is not None:
        lines += [
            "",
            "## Encoder",
            "",
            f"- count mismatch before: {100 * r['encoder_mismatch_before']:.3f} %, "
            f"after: {100 * r['encoder_mismatch_after']:.3f} % (held out)",
        ]
    lines += _encoder_markdown(r)
    lines += _simulation_markdown(r)
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in r.get("figures", [])]
    return "\n".join(lines) + "\n"


def _physics_step_words(r: dict[str, Any]) -> str:
    h = r.get("physics_step_s")
    return "simulated at the asset's physics step" if h is None else f"simulated at a physics step of {h:g} s"


def _encoder_markdown(r: dict[str, Any]) -> list[str]:
    """An encoder-only run's edge fit: what decided, the errors in encoder terms, what the
    run does not determine."""
    e = r.get("encoder_only")
    if not e:
        return []

    def us(x: float | None) -> str:
        return "-" if x is None else f"{1e6 * x:.3g} us"

    lines = [
        "",
        "## Encoder-only calibration (the edge fit)",
        "",
        f"The run has no reference sensor: {e['target_count']} edge instants from the {e['targets']} "
        f"(each known within {us(e['timing_resolution_s'])}), where the angle is k Delta - a. The IDIM "
        "above ran on their position reconstruction and proposed "
        f"{', '.join(e['proposed_by_idim']) or 'nothing'}; the parameters, the offset angle and the "
        "effects added are the edge fit's (multiple shooting on the edge instants: "
        f"anchor window {e['windows']['anchor_s'][0]:.3g}-{e['windows']['anchor_s'][1]:.3g} s from rest, "
        f"{e['windows']['estimation']} estimation and {e['windows']['held_out']} held-out windows), "
        + _physics_step_words(r)
        + ".",
        "",
        "| model | edge residual (held out, counts rms) | edge time error (rms) | edges unmatched | "
        "counts agree |",
        "|---|---|---|---|---|",
    ]
    for name, key in (("nominal", "before"), ("calibrated", "after")):
        x = e[key]
        c = x.get("counts_agreement")
        lines.append(
            f"| {name} | {x['edge_residual_rms_counts']:.4g} | {us(x.get('edge_time_error_rms_s'))} | "
            f"{x['edges_missed']} of {x['edges_matched'] + x['edges_missed']} | "
            f"{'-' if c is None else f'{100 * c:.2f} %'} |"
        )
    lines += ["", "| step | effect | held-out edge residual before -> after (counts) |", "|---|---|---|"]
    for i, st in enumerate(e["steps"][1:], 1):
        span = st.get("window_s")
        where = f" (from {span[0]:.3g} to {span[1]:.3g} s)" if span else ""
        lines.append(
            f"| {i} | {st['action']} {st['effect']}{where} | {st['held_out_rms_counts_before']:.4g} -> "
            f"{st['held_out_rms_counts']:.4g} |"
        )
    if e.get("look_alike"):
        lines += ["", "Effects the edges cannot tell apart:", ""] + [f"- {x}" for x in e["look_alike"]]
    ident = e["identifiability"]
    lines += ["", "### What this run determines", ""]
    if ident.get("undetermined"):
        for u in ident["undetermined"]:
            width = 100 * u["relative_half_width"]
            col = "; collinear" if u["collinear"] else ""
            lines.append(
                f"- **not determined**: {u['combination']} (95 % half-width {width:.3g} % of the "
                f"values{col}). Separate with: {u['separate_with']}."
            )
    else:
        lines.append(f"- every fitted parameter (condition number {ident.get('condition', 0):.3g})")
    half = ident.get("relative_half_width") or {}
    if half:
        lines += ["", "| parameter | 95 % half-width (share of its value) |", "|---|---|"]
        lines += [f"| {k} | {100 * v:.3g} % |" for k, v in half.items()]
    if e.get("fixed"):
        lines += ["", "Held at known values: " + ", ".join(f"{k} = {v:.6g}" for k, v in e["fixed"].items())]
    lines += [f"- {n}" for n in e.get("notes") or []]
    return lines


def _fmt_errors(e: dict[str, Any] | None) -> list[str]:
    if e is None:
        return ["-"] * 5

    def pct(key: str) -> str:
        v = e.get(key)
        return "-" if v is None else f"{v:.4g} %"

    c = e.get("counts_agreement")
    return [
        pct("position_error_pct"),
        pct("velocity_error_pct"),
        pct("acceleration_error_pct"),
        pct("torque_error_pct"),
        "-" if c is None else f"{100 * c:.2f} %",
    ]


def _simulation_markdown(r: dict[str, Any]) -> list[str]:
    """The simulation error before and after, and the output-error refinement."""
    if r.get("sim_mode") is None:
        return []
    lines = [
        "",
        "## Simulation error (the model simulated against the run)",
        "",
        f"Mode: {r['sim_mode']}, {_physics_step_words(r)}. Selection of the effects used the IDIM "
        "torque error above; the "
        "simulation error is reported, and refines the chosen structure's parameters.",
        "",
        "| model | data | position | velocity | acceleration | command | counts agree |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = [
        ("nominal", "held out", r.get("sim_error_before")),
        ("calibrated", "held out", r.get("sim_error_after")),
        ("nominal", "estimation", r.get("sim_error_before_estimation")),
        ("calibrated", "estimation", r.get("sim_error_after_estimation")),
    ]
    cl = r.get("sim_error_closed_loop") or {}
    if cl.get("before") is not None:
        rows += [
            ("nominal", "closed loop, whole run", cl.get("before")),
            ("calibrated", "closed loop, whole run", cl.get("after")),
        ]
    if cl.get("before_held_out") is not None:
        rows += [
            ("nominal", "closed loop, validation run", cl.get("before_held_out")),
            ("calibrated", "closed loop, validation run", cl.get("after_held_out")),
        ]
    for model, data, e in rows:
        lines.append(f"| {model} | {data} | " + " | ".join(_fmt_errors(e)) + " |")
    ref = r.get("refinement")
    if ref:
        lines += [
            "",
            f"Refinement: {ref['method']}; {ref['iterations']} iterations, {ref['evaluations']} model "
            f"evaluations, {ref['windows']} windows, {ref['wall_s']:.1f} s. {ref['reason']}.",
            "",
            "| parameter | IDIM | refined | 95 % interval (half-width) |",
            "|---|---|---|---|",
        ]
        for k, v in ref["before"].items():
            after = ref["after"].get(k)
            half = ref["intervals"].get(k)
            lines.append(
                f"| {k} | {v:.6g} | {'-' if after is None else f'{after:.6g}'} | "
                f"{'-' if half is None else f'{half:.3g}'} |"
            )
        lines += [f"- {n}" for n in ref.get("notes") or []]
    lines += [f"- {n}" for n in r.get("sim_notes") or []]
    return lines
