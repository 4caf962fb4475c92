"""Analysis plots (matplotlib, the optional ``plots`` extra; imported only when a plot is asked for)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from navd.model.constants import STANDARD_GRAVITY_MPS2
from navd.model.errors import UsageError

_TERM_STYLE = {
    "Q": ("quantisation", ":"),
    "N": ("white rate N", "--"),
    "B": ("bias instability B", "-."),
    "K": ("rate random walk K", (0, (5, 1, 1, 1))),
    "R": ("rate ramp R", (0, (1, 2))),
    "GM": ("Gauss-Markov", (0, (3, 1, 1, 1, 1, 1))),
}
_SCALE = {"gyro": (180 / np.pi, "deg/s"), "accel": (1000 / STANDARD_GRAVITY_MPS2, "mg"), "mag": (1.0, "uT")}


def _plt() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UsageError("plots need matplotlib: pip install 'navd[plots]'") from None
    return plt


def _save(fig: Any, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110)
    _plt().close(fig)
    return p


def allan_plot(analysed: dict[str, Any], path: str | Path, title: str = "") -> Path:
    """Log-log Allan deviation per sensor (one panel each), 1-sigma bands, fitted model and terms."""
    from navd.analysis.inputs import kind
    from navd.analysis.noise_fit import model_adev, term_adev

    plt = _plt()
    groups = [g for g in ("gyro", "accel", "mag") if any(kind(n) == g for n in analysed)]
    fig, axes = plt.subplots(1, len(groups), figsize=(6.2 * len(groups), 5.0), squeeze=False)
    colors = {"x": "tab:blue", "y": "tab:orange", "z": "tab:green"}
    for ax, g in zip(axes[0], groups, strict=True):
        f, unit = _SCALE[g]
        for name, ca in analysed.items():
            if kind(name) != g:
                continue
            axis = name[-1]
            r = ca.result
            col = colors.get(axis, "k")
            ax.fill_between(r.taus_s, r.adev_lo * f, r.adev_hi * f, color=col, alpha=0.18, lw=0)
            ax.loglog(r.taus_s, r.adev * f, "o", ms=3.5, color=col, label=f"{name}")
            if ca.fit is not None:
                tt = np.geomspace(r.taus_s[0], r.taus_s[-1], 200)
                ax.loglog(tt, model_adev(ca.fit, tt) * f, "-", color=col, lw=1.2, alpha=0.9)
                terms = ", ".join(
                    f"{k}={t.value:.3g}" for k, t in ca.fit.terms.items() if k in ("N", "B", "K") and t.value > 0
                )
                ax.plot([], [], " ", label=f"  {terms}")
                if axis == "x":  # term lines for the x axis only, to keep the panel readable
                    for k, t in ca.fit.terms.items():
                        if t.value_si <= 0:
                            continue
                        lab, ls = _TERM_STYLE[k]
                        ax.loglog(tt, term_adev(ca.fit, k, tt) * f, ls=ls, color="0.35", lw=0.9, label=f"x: {lab}")
        ax.set_xlabel("averaging time tau [s]")
        ax.set_ylabel(f"Allan deviation [{unit}]")
        ax.set_title(f"{g}" + (" (N deg/sqrt(h), B deg/h, K deg/h/sqrt(h))" if g == "gyro" else
                               " (N m/s/sqrt(h), B m/s^2, K m/s^2/sqrt(h))" if g == "accel" else ""), fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
        lo = min(float(np.nanmin(ca.result.adev_lo)) for n, ca in analysed.items() if kind(n) == g) * f
        hi = max(float(np.nanmax(ca.result.adev_hi)) for n, ca in analysed.items() if kind(n) == g) * f
        ax.set_ylim(lo / 2, hi * 2)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def frame_stats_plot(report: dict[str, Any], path: str | Path, title: str = "") -> Path:
    """Frame means (with +-1 std of the frame) over time per sensor, warm-up marked."""
    plt = _plt()
    chans = report["channels"]
    groups = [g for g in ("gyro", "accel", "mag") if any(n.startswith(g) for n in chans)]
    fig, axes = plt.subplots(2, len(groups), figsize=(6.2 * len(groups), 6.4), squeeze=False, sharex=True)
    colors = {"x": "tab:blue", "y": "tab:orange", "z": "tab:green"}
    for j, g in enumerate(groups):
        f, unit = _SCALE[g]
        for name, c in chans.items():
            if not name.startswith(g):
                continue
            t = np.asarray(c["frames"]["t_s"]) / 60.0
            mu = np.asarray(c["frames"]["mean"]) * f
            sd = np.asarray(c["frames"]["std"]) * f
            col = colors.get(name[-1], "k")
            ref = c["settled_mean"] * f
            axes[0, j].plot(t, mu - ref, ".-", ms=2.5, lw=0.7, color=col, label=f"{name} (minus settled {ref:.4g})")
            axes[1, j].plot(t, sd, ".-", ms=2.5, lw=0.7, color=col, label=name)
            w = c.get("warmup_s")
            if w:
                axes[0, j].axvline(w / 60.0, color=col, ls="--", lw=0.8)
        axes[0, j].set_ylabel(f"frame mean - settled [{unit}]")
        axes[1, j].set_ylabel(f"frame std [{unit}]")
        axes[1, j].set_xlabel("time [min]")
        axes[0, j].set_title(f"{g}: {report['frame']}-sample frames (dashed: warm-up end)", fontsize=9)
        for a in axes[:, j]:
            a.grid(True, alpha=0.3)
            a.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def spectrum_plot(report: dict[str, Any], path: str | Path, title: str = "", extra: Sequence[tuple[str, Any]] = ()) -> Path:
    """Welch amplitude spectral density per sensor with the useful bandwidth marked."""
    plt = _plt()
    chans = report["channels"]
    groups = [g for g in ("gyro", "accel", "mag") if any(n.startswith(g) for n in chans)]
    fig, axes = plt.subplots(1, len(groups), figsize=(6.2 * len(groups), 4.6), squeeze=False)
    colors = {"x": "tab:blue", "y": "tab:orange", "z": "tab:green"}
    for j, g in enumerate(groups):
        f, unit = _SCALE[g]
        ax = axes[0, j]
        for name, c in chans.items():
            if not name.startswith(g):
                continue
            sp = c["spectrum"]
            fr = np.asarray(sp["f_hz"])
            asd = np.sqrt(np.asarray(sp["psd"])) * f
            col = colors.get(name[-1], "k")
            ax.loglog(fr[1:], asd[1:], lw=0.8, color=col, label=f"{name}: bandwidth {sp['bandwidth_hz']:.2g} Hz")
            ax.axvline(sp["bandwidth_hz"], color=col, ls="--", lw=0.7)
        for label, (fr, asd_si) in extra:
            if label.startswith(g):
                ax.loglog(fr[1:], np.asarray(asd_si)[1:] * f, lw=0.8, color="k", alpha=0.6, label=label)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(f"amplitude spectral density [{unit}/sqrt(Hz)]")
        ax.set_title(f"{g}: Welch spectrum (dashed: useful bandwidth)", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def events_plot(t_s: Any, fwd_mps2: Any, t_gnss_s: Any, speed_mps: Any, events: Sequence[Any], path: str | Path,
                title: str = "", vib_t_s: Any = None, vib_rms: Any = None) -> Path:
    """Speed and forward specific force over a drive with the detected events marked."""
    plt = _plt()
    n = 3 if vib_t_s is not None else 2
    fig, axes = plt.subplots(n, 1, figsize=(12.5, 2.4 * n + 1.2), sharex=True)
    axes[0].plot(t_gnss_s, speed_mps, "-", color="k", lw=1.0, label="GNSS speed")
    axes[0].set_ylabel("speed [m/s]")
    axes[1].plot(t_s, fwd_mps2, "-", color="tab:blue", lw=0.7, label="forward specific force, 2 Hz low-pass")
    axes[1].set_ylabel("forward [m/s^2]")
    if vib_t_s is not None:
        axes[2].plot(vib_t_s, vib_rms, "-", color="tab:purple", lw=0.8, label="vibration RMS in band (1 s)")
        axes[2].set_ylabel("vibration [m/s^2]")
    style = {"vehicle.gear_shift": ("tab:red", "gear shift"), "vehicle.door": ("tab:green", "door"),
             "vehicle.passenger": ("tab:orange", "passenger"), "vehicle.engine_on": ("tab:purple", "engine on"),
             "vehicle.engine_off": ("tab:gray", "engine off")}
    seen: set[str] = set()
    for e in events:
        col, lab = style.get(e.kind, ("k", e.kind))
        for ax in axes:
            ax.axvline(e.t, color=col, lw=0.9, alpha=0.35 + 0.6 * float(e.confidence or 0.5),
                       label=lab if (ax is axes[0] and lab not in seen) else None)
        seen.add(lab)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
