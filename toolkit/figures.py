"""Paper-style figures of a preset run (PNG, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.grid": True, "grid.alpha": 0.3})
    return plt


def save_figure(fig, path, dpi: int = 120) -> Path:
    """Save ``fig`` to ``path`` (parents created) as PNG, close it, return the path."""
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _phase_lines(ax, phases):
    for label, t0, _ in phases[1:]:
        ax.axvline(t0, color="k", ls="--", lw=0.6, alpha=0.6)


def preset_figures(config, ctrl, plant, reference, out: Path) -> list[Path]:
    """Write the figures of a fitted :class:`~toolkit.rc.DeepESNController` run.

    - ``inversion.png``: the readout replayed over layer 1's training data against
      the exploration input (paper Fig. 5a);
    - ``trajectory.png``: outputs and reference, ``|y - r|`` on a log axis, and the
      control input, with the training/control phases marked (Figs. 5b-c, 6, 7b-c);
    - ``phase.png``: the phase portrait of the run and the reference (Figs. 5d, 7a).

    Returns
    -------
    list of Path
    """
    plt = _plt()
    out = Path(out)
    paths = []
    hist = ctrl.history_
    names = list(plant.outputs)
    first = ctrl.layers_[0] if ctrl.layers_ else None
    if first is not None and getattr(first, "inversion_trace_", None) is not None:
        t, vt, vhat = first.inversion_trace_
        fig, ax = plt.subplots(figsize=(7, 2.6))
        ax.plot(t, vt[:, 0], lw=0.8, label=r"$v_{train,1}$")
        ax.plot(t, vhat[:, 0], lw=0.8, alpha=0.8, label=r"$v_1 = W_{out} u$")
        ax.set_xlabel("t")
        ax.set_title(f"{config.name}: plant inversion, layer 1 (NRMSE {first.inversion_error_:.2f})")
        ax.legend(loc="upper right")
        fig.tight_layout()
        paths.append(out / "inversion.png")
        fig.savefig(paths[-1], dpi=130)
        plt.close(fig)
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for j in range(hist.y.shape[1]):
        axes[0].plot(hist.t, hist.y[:, j], lw=0.7, label=names[j])
        axes[0].plot(hist.t, hist.r[:, j], "k:", lw=0.7)
    axes[0].set_ylabel("y, r (dotted)")
    axes[0].legend(loc="upper right", ncol=3)
    err = np.linalg.norm(hist.y - hist.r, axis=1)
    axes[1].semilogy(hist.t, np.where(np.isfinite(err) & (err > 0), err, np.nan), lw=0.7)
    axes[1].set_ylabel(r"$|y - r|$")
    axes[2].plot(hist.t, hist.v, lw=0.6)
    axes[2].set_ylabel("v")
    axes[2].set_xlabel("t")
    for ax in axes:
        _phase_lines(ax, hist.phases)
    rows = ", ".join(f"L{r['layer']}: {r['control_error']:.2g}" for r in ctrl.report_
                     if r.get("control_error") is not None)
    axes[0].set_title(f"{config.name}: training and control phases\ncontrol error {rows}")
    fig.tight_layout()
    paths.append(out / "trajectory.png")
    fig.savefig(paths[-1], dpi=130)
    plt.close(fig)
    if hist.y.shape[1] >= 2:
        i, j = (0, 2) if hist.y.shape[1] >= 3 else (0, 1)
        fig, ax = plt.subplots(figsize=(4.5, 4.5))
        ax.plot(hist.y[:, i], hist.y[:, j], lw=0.3, color="0.6", label="closed loop (all phases)")
        last = hist.window(hist.phases[-1][1]) if hist.phases else hist
        ax.plot(last.y[:, i], last.y[:, j], lw=0.8, color="C0", label="final control phase")
        tt = np.linspace(hist.t[0], hist.t[-1], 4000)
        rr = reference(tt)
        ax.plot(rr[:, i], rr[:, j], "k-", lw=1.2, label="reference")
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j])
        ax.legend(loc="lower right", fontsize=7)
        fig.tight_layout()
        paths.append(out / "phase.png")
        fig.savefig(paths[-1], dpi=130)
        plt.close(fig)
    return paths
