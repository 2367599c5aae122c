"""Figures of a device card: Fig. 3(b)-(e) and Fig. 12(a) of the paper, as PNG files.

Everything is drawn from the card's sampled curves and fits, so a shipped card can be
plotted without ngspice.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cimloc.device.card import DeviceCard
from cimloc.fileio import atomic_path
from cimloc.maps.hmg import log_gaussian_like
from cimloc.plotting import pyplot

__all__ = ["draw_figures", "FIGURES"]

#: File names of the figures, in the order they are drawn.
FIGURES = (
    "fig3b_sweep_1d.png",
    "fig3c_programming.png",
    "fig3d_contour.png",
    "fig3e_surface.png",
    "fig12a_transient.png",
)


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    return path


def _fig3b(card: DeviceCard, plt):
    c = card.curves["dc_1d"]
    v = np.asarray(c["v_V"])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for a, col in zip("XYZ", ("C0", "C1", "C2")):
        i = np.asarray(c[f"i_{a}_A"])
        f = card.fits[f"eq10_1d_{a}"]
        model = f["i0_A"] * np.exp(log_gaussian_like(v - f["mu_V"], f["sigma_V"], f["alpha_V"]))
        ax1.plot(v, i / i.max(), color=col, label=f"6T-INV, $V_{a}$ swept")
        ax1.plot(v, model / i.max(), "--", color=col, lw=1)
        ax2.semilogy(v, i, color=col, label=f"$V_{a}$ (ngspice)")
        ax2.semilogy(v, model, "--", color=col, lw=1, label=f"eq. 10 fit ({f['rms_log10']:.3f} dec)")
    ax1.set(xlabel="gate voltage (V)", ylabel="$I_{INV}$ (normalized)", title="(b) linear")
    ax2.set(
        xlabel="gate voltage (V)",
        ylabel="$I_{INV}$ (A)",
        title="(b) log domain",
        ylim=(np.asarray(c["i_X_A"]).max() * 1e-5, np.asarray(c["i_X_A"]).max() * 3),
    )
    ax1.legend(fontsize=8)
    ax2.legend(fontsize=7)
    fig.suptitle(f"{card.pdk} {card.corner}, VDD = {card.vdd_V:g} V, others at {c['fixed_V']:g} V")
    fig.tight_layout()
    return fig


def _fig3c(card: DeviceCard, plt):
    c = card.curves["programming"]
    v = np.asarray(c["v_V"])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for d, i in zip(c["curve_d_V"], c["curves_A"]):
        i = np.asarray(i)
        ax1.plot(v, i / i.max(), label=f"$\\Delta V_{{TH}}$ = {d:+.2f} V")
    ax1.set(xlabel="$V_X$ (V)", ylabel="$I_{INV}$ (normalized)", title="(c) programming the peak")
    ax1.legend(fontsize=8)
    d = np.asarray(c["d_V"])
    ax2.plot(d, c["mu_V"], "o-", label="ngspice")
    ax2.plot(d, card.fits["peaks_1d"]["X"]["mu_V"] + card.dmu_dD * d, "k--", lw=1, label=f"slope {card.dmu_dD:.3f} V/V")
    ax2.set(xlabel="$\\Delta V_{TH}$ = D (V)", ylabel="peak position $\\mu$ (V)", title="(c) $\\mu$(D)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _grid2d(card: DeviceCard):
    c = card.curves["dc_2d"]
    vx, vy = np.asarray(c["vx_V"]), np.asarray(c["vy_V"])
    i = np.asarray(c["i_A"])
    gy, gx = np.meshgrid(vy, vx, indexing="ij")
    pts = np.stack([gx, gy, np.full_like(gx, c["vz_V"])], axis=-1)
    return gx, gy, i, np.exp(card.log_current(pts))


def _fig3d(card: DeviceCard, plt):
    gx, gy, i, model = _grid2d(card)
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    levels = i.max() * np.array([0.05, 0.2, 0.4, 0.6, 0.8, 0.95])
    cs = ax.contour(gx, gy, i, levels=levels, colors="C0")
    ax.contour(gx, gy, model, levels=levels, colors="C3", linestyles="--")
    ax.clabel(cs, fmt=lambda x: f"{x / i.max():.2f}", fontsize=7)
    ax.set(
        xlabel="$V_X$ (V)",
        ylabel="$V_Y$ (V)",
        title=f"(d) ngspice (solid) vs HMG eq. 11 (dashed), $V_Z$ = {card.curves['dc_2d']['vz_V']:g} V",
    )
    ax.title.set_fontsize(9)
    fig.tight_layout()
    return fig


def _fig3e(card: DeviceCard, plt):
    gx, gy, i, _ = _grid2d(card)
    fig = plt.figure(figsize=(6, 4.5))
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(gx, gy, i / i.max(), cmap="viridis", linewidth=0)
    ax.set(xlabel="$V_X$ (V)", ylabel="$V_Y$ (V)", zlabel="$I_{INV}$ (normalized)", title="(e) surface")
    fig.tight_layout()
    return fig


def _fig12a(card: DeviceCard, plt):
    c = card.curves["transient"]
    t = np.asarray(c["t_ns"])
    i = np.asarray(c["i_A"])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogy(t, np.maximum(i, 1e-12), label="$I_{LL}$ (one column)")
    ax.axhline(c["i_final_A"], color="k", lw=0.8, ls=":")
    ax.axvspan(
        c["t_step_ns"],
        c["t_step_ns"] + c["settle_ns"],
        color="C1",
        alpha=0.2,
        label=f"settling to 1 %: {c['settle_ns']:.2f} ns",
    )
    ax.set(
        xlabel="time (ns)",
        ylabel="current (A)",
        ylim=(1e-10, 3 * np.max(i)),
        title=f"(12a) step 0 V -> {card.meta['settle']['step_V'][1]:g} V on V_X = V_Y = V_Z, "
        f"C_load = {card.c_load_F * 1e15:g} fF",
    )
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def draw_figures(card: DeviceCard, folder: str | os.PathLike) -> list[Path]:
    """Draw Fig. 3(b)-(e) and Fig. 12(a) of ``card`` into ``folder`` (names in :data:`FIGURES`)."""
    plt = pyplot()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, make in zip(FIGURES, (_fig3b, _fig3c, _fig3d, _fig3e, _fig12a)):
        fig = make(card, plt)
        try:
            out.append(_save(fig, folder / name))
        finally:
            plt.close(fig)
    return out
