"""``compare.json``, a Markdown and an HTML report, and their figures."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .._io import write_json, write_text_atomic
from .._render import render
from ._runner import CompareResult

_FLOOR = 1e-16  # log axes: exact zeros are drawn here


def _num(x: float | None, digits: int = 2) -> str:
    if x is None:
        return "–"
    x = float(x)
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e4:
        return f"{x:.{digits + 1}g}"
    return f"{x:.{digits}e}".replace("e-0", "e-").replace("e+0", "e+")


def _ms(x: float | None) -> str:
    return "–" if x is None else f"{1e3 * x:.3g}"


def _successes(row: Any) -> str:
    if row.get("successes") is None:
        return "–"
    return f"{row['successes']}/{row['starts']}"


def nominal_table(result: CompareResult) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the nominal comparison."""
    t = result.task
    w0, w1 = t.duration - t.window, t.duration
    head = ["controller", "needs", f"successes (mean error < {t.success_tol:g})",
            "final error (median / max)", f"mean error over [{w0:g}, {w1:g}] (median / max)",
            f"settling time (tol {t.success_tol:g})", "RMS |v|", "max |v_j|",
            "step median / p95 (ms), deployment footing", "Python step median (ms)", "operations per step",
            "design / training (s)", "solver failures",
            "margin at the target (check)", "note"]
    rows = []
    for r in result.rows:
        rows.append([
            f"{r['controller']}: {r.get('label', '')}", r.get("needs") or "–", _successes(r),
            f"{_num(r['final_error'])} / {_num(r.get('final_error_max'))}",
            f"{_num(r['mean_error'])} / {_num(r.get('mean_error_max'))}",
            _num(r.get("settling_time")), _num(r.get("control_rms")), _num(r.get("control_max")),
            f"{_ms(r.get('step_seconds_median'))} / {_ms(r.get('step_seconds_p95'))}"
            + (f" ({r.get('step_path')})" if r.get("step_path") else ""),
            _ms(r.get("step_python_seconds_median")), _operations(r),
            _num(r.get("design_seconds")), str(r.get("solver_failures", 0)), _margin(r),
            r.get("note") or "",
        ])
    return head, rows


def _operations(r: Any) -> str:
    """``7300 MACs`` or ``1.2 iterations`` per step, and the interval a step covers."""
    parts = []
    if r.get("step_macs") is not None:
        parts.append(f"{r['step_macs']} MACs")
    if r.get("step_iterations") is not None:
        parts.append(f"{r['step_iterations']:.2f} iterations")
    if r.get("step_dt") is not None:
        parts.append(f"every {_num(r['step_dt'])}")
    return ", ".join(parts) or "–"


def _margin(r: Any) -> str:
    """``abscissa -2.8 (growth 5e-10)`` or ``radius 0.98 (...)``, or why there is none."""
    if r.get("margin") is None:
        return "–" if not r.get("margin_note") else f"– ({r.get('margin_note')})"
    word = "abscissa" if r.get("margin_kind") == "continuous" else "radius"
    over = f" over {_num(r['margin_horizon'])}" if r.get("margin_horizon") is not None else ""
    return f"{word} {_num(r['margin'])} (growth {_num(r.get('margin_growth'))}{over})"


def study_table(result: CompareResult, study: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows of one robustness study: controllers down, settings across."""
    entries = [r for r in result.robustness if r["study"] == study]
    settings = list(dict.fromkeys(r["setting"] for r in entries))
    names = list(dict.fromkeys(r["controller"] for r in entries))
    nominal = {r["controller"]: r for r in result.rows}
    head = ["controller", "nominal"] + settings
    rows = []
    for name in names:
        nom = nominal.get(name, {})
        line = [name, f"{_successes(nom)}, {_num(nom.get('mean_error'))}" if nom else "–"]
        for s in settings:
            e = next((r for r in entries if r["controller"] == name and r["setting"] == s), None)
            if e is None:
                line.append("–")
            elif e.get("successes") is None:
                line.append(e.get("note", "–"))
            else:
                line.append(f"{_successes(e)}, {_num(e.get('mean_error'))}"
                            + (f", {e['solver_failures']} failed solves" if e.get("solver_failures") else ""))
        rows.append(line)
    return head, rows


def mismatch_summary(result: CompareResult) -> list[str]:
    """One sentence per controller: its worst mismatch setting, against its nominal error."""
    out = []
    entries = [r for r in result.robustness if r["study"] == "mismatch" and r.get("successes") is not None]
    nominal = {r["controller"]: r for r in result.rows}
    for name in dict.fromkeys(r["controller"] for r in entries):
        mine = [r for r in entries if r["controller"] == name]
        worst = max(mine, key=lambda r: (-(r["successes"] / max(r["starts"], 1)),
                                         r["mean_error"] if r["mean_error"] is not None else np.inf))
        fails = [r["setting"] for r in mine if r["successes"] < r["starts"]]
        nom = nominal.get(name, {})
        out.append(
            f"**{name}** ({nom.get('needs') or '?'}): nominal mean error {_num(nom.get('mean_error'))}; "
            f"worst setting {worst['setting']}: {_successes(worst)} successes, mean error "
            f"{_num(worst['mean_error'])}"
            + (f"; fails somewhere in {', '.join(fails)}" if fails else "; succeeds in every setting")
            + ".")
    return out


# -- figures ----------------------------------------------------------------------------


def attractor_box(result: CompareResult) -> tuple[np.ndarray, np.ndarray]:
    """Per output, the range of the free plant over the stretch the starts are drawn from.

    Parameters
    ----------
    result : CompareResult

    Returns
    -------
    (ndarray, ndarray)
        Lowest and highest output, shape ``(n_outputs,)``, widened to include the
        reference of the first start.
    """
    from ..sim import simulate

    t = result.task
    plant = result.experiment.build_plant().replace(measurement_noise=0.0, process_noise=0.0)
    free = simulate(plant, None, None, duration=t.transient + t.span, seed=0,
                    record_every=max(1, int((t.transient + t.span) / plant.h / 10_000)))  # ~10k records
    assert not isinstance(free, list)
    y = free.window(t.transient).y if t.span > 0 else free.y
    lo, hi = np.min(y, axis=0), np.max(y, axis=0)
    first = next((v for v in result.traces.values() if v is not None), None)
    if first is not None and len(first.r):
        lo, hi = np.minimum(lo, first.r.min(axis=0)), np.maximum(hi, first.r.max(axis=0))
    return lo, hi


def _figures(result: CompareResult, out: Path) -> list[tuple[str, str]]:
    from ..figures import LINESTYLES, labelled, pyplot

    plt = pyplot()
    made: list[tuple[str, str]] = []
    traces = {k: v for k, v in result.traces.items() if v is not None}
    if not traces:
        return made
    t = result.task
    first = next(iter(traces.values()))
    m = first.y.shape[1]
    plant = result.experiment.build_plant()
    unit = plant.time_unit
    lo_box, hi_box = attractor_box(result)
    fig, axes = plt.subplots(m, 1, figsize=(9, 2.2 * m + 0.8), sharex=True, squeeze=False,
                             layout="constrained")
    for j, ax in enumerate(axes[:, 0]):
        pad = 0.08 * (hi_box[j] - lo_box[j]) + 1e-12
        lo, hi = lo_box[j] - pad, hi_box[j] + pad
        for i, (name, run) in enumerate(traces.items()):
            ls = LINESTYLES[i % len(LINESTYLES)]
            if run.diverged:  # marked, not drawn: a diverging curve would fill the panel
                td = run.t[-1] if len(run.t) else 0.0
                ax.plot([td], [hi], marker="x", ms=7, color=f"C{i}", ls="none", clip_on=False,
                        label=f"{name}: diverged at t = {td:.3g}")
                continue
            ax.plot(run.t, np.clip(run.y[:, j], lo, hi), lw=0.9, ls=ls, color=f"C{i}", label=name)
        ax.plot(first.t, first.r[:, j], "k:", lw=1.0, label="reference")
        ax.set_ylim(lo, hi)
        ax.set_ylabel(labelled(plant.outputs[j] if j < len(plant.outputs) else f"y{j + 1}", plant.units))
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(5, len(labels)), fontsize=7)
    axes[-1, 0].set_xlabel(f"time since the start ({unit})")
    fig.suptitle(f"{result.experiment.name}: trajectories from the first start", fontsize=9)
    fig.savefig(out / "trajectories.png", dpi=110)
    plt.close(fig)
    made.append(("trajectories.png", "Outputs from the first start (reference dotted), clipped to the "
                                     "free attractor's box; a diverged run is marked x at its divergence "
                                     "time, not drawn."))

    fig, ax = plt.subplots(figsize=(9, 4))
    for i, (name, run) in enumerate(traces.items()):
        ax.semilogy(run.t, np.maximum(run.error, _FLOOR), lw=0.9, color=f"C{i}",
                    label=name + (" (diverged: x)" if run.diverged else ""))
        if run.diverged and len(run.t):
            ax.plot([run.t[-1]], [max(float(run.error[-1]), _FLOOR) if np.isfinite(run.error[-1]) else 1.0],
                    marker="x", ms=7, color=f"C{i}", ls="none")
    ax.axhline(t.success_tol, color="k", ls=":", lw=0.8, label="success tolerance")
    ax.axvspan(t.duration - t.window, t.duration, color="0.9", zorder=0, label="error window")
    ax.set_xlabel(f"time since the start ({unit})")
    ax.set_ylabel("|g(x) - r|")
    ax.legend(fontsize=7, ncol=3)
    ax.set_title(f"{result.experiment.name}: control error (log axis)")
    fig.tight_layout()
    fig.savefig(out / "error.png", dpi=110)
    plt.close(fig)
    made.append(("error.png", "Control error against time, log axis; the shaded band is the "
                              "averaging window."))

    fig, ax = plt.subplots(figsize=(9, 4))
    for name, run in traces.items():
        ax.semilogy(run.t, np.maximum(np.linalg.norm(run.v, axis=1), _FLOOR), lw=0.9, label=name)
    ax.set_xlabel(f"time since the start ({unit})")
    ax.set_ylabel("|v|")
    ax.legend(fontsize=7, ncol=3)
    ax.set_title(f"{result.experiment.name}: control effort")
    fig.tight_layout()
    fig.savefig(out / "effort.png", dpi=110)
    plt.close(fig)
    made.append(("effort.png", "Control effort |v(t)| from the first start, log axis."))

    for study in ("noise", "mismatch", "bounds"):
        entries = [r for r in result.robustness if r["study"] == study and r.get("successes") is not None]
        if not entries:
            continue
        settings = list(dict.fromkeys(r["setting"] for r in result.robustness if r["study"] == study))
        fig, ax = plt.subplots(figsize=(9, 4))
        for name in dict.fromkeys(r["controller"] for r in entries):
            ys = []
            for s in settings:
                e = next((r for r in entries if r["controller"] == name and r["setting"] == s), None)
                ys.append(np.nan if e is None or e["mean_error"] is None else max(e["mean_error"], _FLOOR))
            ax.semilogy(range(len(settings)), ys, "o-", lw=0.9, label=name)
        ax.axhline(t.success_tol, color="k", ls=":", lw=0.8, label="success tolerance")
        ax.set_xlabel(f"{study} setting")
        ax.set_xticks(range(len(settings)))
        ax.set_xticklabels(settings, rotation=20, fontsize=8)
        ax.set_ylabel("median time-averaged error")
        ax.legend(fontsize=7, ncol=3)
        ax.set_title(f"{result.experiment.name}: {study}")
        fig.tight_layout()
        fig.savefig(out / f"robustness_{study}.png", dpi=110)
        plt.close(fig)
        made.append((f"robustness_{study}.png", f"Median time-averaged error in the {study} study "
                                                "(missing points: no successful or feasible run)."))
    return made


# -- documents --------------------------------------------------------------------------


_STUDY_TEXT = {
    "noise": "Measurement noise: white noise of standard deviation sigma_y on every output, "
             "at three levels; the error is scored on the true output. The dESN trains on the "
             "noisy plant.",
    "mismatch": "Model mismatch: the model-based controllers are designed on the nominal "
                "parameters and run on the perturbed plant; the dESN trains on the perturbed plant "
                "as it is, as a model-free controller would. The reference is the nominal one.",
    "bounds": "Input bounds: the MPCs take the bound as a constraint; LQR, delayed feedback and "
              "the dESN are saturated. A bound below the input the target needs is refused at "
              "design time (shown as infeasible). A saturated dESN runs through its Python step, "
              "sampled with zero-order hold at the plant step h, not the compiled path that "
              "integrates plant and reservoirs together: at Mackey-Glass's h = 0.1 that alone "
              "changes its behaviour (compare a bound that is never reached with the nominal row).",
}


def write_report(result: CompareResult, out: str | os.PathLike[str], *,
                 figures: bool = True) -> dict[str, Any]:
    """Write ``compare.json``, ``compare.md``, ``compare.html`` and the figures to ``out``.

    Parameters
    ----------
    result : CompareResult
    out : path-like
        Folder (created).
    figures : bool, default True
        Write the PNG figures (embedded in ``compare.html``).

    Returns
    -------
    dict
        ``{"json", "markdown", "html", "figures"}`` paths.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "compare.json", result.to_json())
    figs = _figures(result, out) if figures else []
    t = result.task
    intro = (f"Task **{result.experiment.name}**: {result.n_starts} start(s) on the attractor per seed, seeds "
             f"{', '.join(map(str, result.seeds))}; each run lasts {t.duration:g} time units. "
             f"*Final error*: |g(x) - r| at the end of the run; *mean error*: its time average "
             f"over the window [{t.duration - t.window:g}, {t.duration:g}] since the start "
             f"(with exact models the model-based controllers converge exponentially, so the "
             f"window average measures the transient tail). A run succeeds if it does not "
             f"diverge and its mean error is below {t.success_tol:g}. Medians over the runs; "
             f"peaks are maxima. Step time: wall time of one `step` call.")
    fig = lambda name, caption: {"name": name, "caption": caption}  # noqa: E731
    studies = []
    for study in dict.fromkeys(r["study"] for r in result.robustness):
        studies.append({"name": study, "text": _STUDY_TEXT.get(study, ""), "table": study_table(result, study),
                        "summary": mismatch_summary(result) if study == "mismatch" else [],
                        "figures": [fig(n, c) for n, c in figs[3:] if n == f"robustness_{study}.png"]})
    context = {"name": result.experiment.name, "intro": intro, "out": str(out),
               "design": ", ".join(f"{k} = {v}" for k, v in t.design.items()),
               "nominal": nominal_table(result), "figures": [fig(n, c) for n, c in figs[:3]],
               "studies": studies, "notes": list(result.notes), "seconds": result.seconds}
    write_text_atomic(out / "compare.md", render("compare.md.j2", **context))
    write_text_atomic(out / "compare.html", render("compare.html.j2", **context))
    return {"json": out / "compare.json", "markdown": out / "compare.md", "html": out / "compare.html",
            "figures": [out / n for n, _ in figs]}
