"""`navd evaluate --report DIR`: PNG plots of an outage study and a Markdown summary linking them.

matplotlib comes from the optional ``plots`` extra and is imported only here,
inside the functions (``pip install 'navd[plots]'``).  Figures are made with
``matplotlib.figure.Figure`` directly (no pyplot state, no display needed).

Per outage set (one length of one plan group):

* ``trajectory_<set>.png``: the reference on east/north with the outage
  segments marked, and each filter's solution through the outages;
* ``speed_<set>.png``: horizontal speed against the reference, outages shaded;
* ``errors_<set>.png``: horizontal position error in the outages per filter,
  with the filter's own 3-sigma envelope;

and ``metrics.png``: per-filter bars of the summary metrics for every set.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from navd.analysis.metrics import KMH_PER_MPS, error_series, summarize
from navd.study.evaluate import Study, format_tables

COLORS = {
    "baseline": "#7f7f7f",
    "lkf": "#1f77b4",
    "kpka": "#17becf",
    "ikf": "#9467bd",
    "ekf": "#2ca02c",
    "aekf": "#bcbd22",
    "ukf": "#d62728",
    "pf": "#8c564b",
    "ins": "#ff7f0e",
    "ins-ukf": "#e377c2",
}


def _color(name: str, i: int) -> str:
    return COLORS.get(name, f"C{i % 10}")


def _figure(w: float, h: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=110, layout="constrained")


def set_name(group: str, length_s: float) -> str:
    return f"{group}_{length_s:g}s"


def plot_trajectory(study: Study, group: str, length_s: float, path: Path) -> None:
    inp = study.inputs
    ref = inp.reference
    fig = _figure(8.0, 7.0)
    ax = fig.add_subplot()
    ax.plot(ref.en_m[:, 0], ref.en_m[:, 1], color="#bbbbbb", lw=1.0, label="reference (RTK)")
    windows = [o for o in study.windows if o.group == group and o.length_s == length_s]
    for k, o in enumerate(windows):
        w = ref.window(o.start_s, o.end_s)
        ax.plot(w.en_m[:, 0], w.en_m[:, 1], color="black", lw=3.0, alpha=0.85, label="reference in outages" if k == 0 else None)
        if len(w):
            ax.annotate(f"{inp.rel(o.start_s):g}", w.en_m[0], fontsize=7, xytext=(3, 3), textcoords="offset points")
    for i, f in enumerate(study.filters):
        for k, c in enumerate(study.cases(group, length_s, f)):
            if len(c.track):
                ax.plot(c.track.en_m[:, 0], c.track.en_m[:, 1], color=_color(f, i), lw=1.3,
                        ls="--" if f == "baseline" else "-", label=f if k == 0 else None)
    # Keep the view on the drive: a diverged filter must not shrink the map to a dot.
    pad = 0.15 * max(np.ptp(ref.en_m[:, 0]), np.ptp(ref.en_m[:, 1]), 50.0)
    ax.set_xlim(ref.en_m[:, 0].min() - pad, ref.en_m[:, 0].max() + pad)
    ax.set_ylim(ref.en_m[:, 1].min() - pad, ref.en_m[:, 1].max() + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{length_s:g} s GPS outages ({group}): solution through each outage, start times in s")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.savefig(path)


def _shade(ax: Any, study: Study, group: str, length_s: float) -> None:
    inp = study.inputs
    for k, o in enumerate(w for w in study.windows if w.group == group and w.length_s == length_s):
        ax.axvspan(inp.rel(o.start_s), inp.rel(o.end_s), color="#ffd8a8", alpha=0.5, lw=0, label="GPS outage" if k == 0 else None)


def plot_speed(study: Study, group: str, length_s: float, path: Path) -> None:
    inp = study.inputs
    ref = inp.reference
    fig = _figure(11.0, 4.5)
    ax = fig.add_subplot()
    _shade(ax, study, group, length_s)
    ax.plot(ref.t_s - inp.t_start_s, ref.speed_mps * KMH_PER_MPS, color="black", lw=1.4, label="reference", zorder=5)
    for i, f in enumerate(study.filters):
        for k, c in enumerate(study.cases(group, length_s, f)):
            if len(c.track):
                ax.plot(c.track.t_s - inp.t_start_s, c.track.speed_mps * KMH_PER_MPS, color=_color(f, i), lw=1.0,
                        label=f if k == 0 else None)
    ax.set_ylim(0, max(10.0, float(ref.speed_mps.max()) * KMH_PER_MPS * 1.4))
    ax.set_xlabel("time since recording start (s)")
    ax.set_ylabel("horizontal speed (km/h)")
    ax.set_title(f"Speed through {length_s:g} s GPS outages ({group})")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=4, loc="upper left")
    fig.savefig(path)


def plot_errors(study: Study, group: str, length_s: float, path: Path) -> None:
    inp = study.inputs
    filters = [f for f in study.filters if study.results[f].error is None]
    n = max(1, len(filters))
    fig = _figure(11.0, 1.9 * n + 0.8)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for i, (ax, f) in enumerate(zip(axes, filters, strict=False)):
        _shade(ax, study, group, length_s)
        col = _color(f, study.filters.index(f))
        for k, c in enumerate(study.cases(group, length_s, f)):
            es = error_series(c.track, inp.reference)
            t = es.t_s - inp.t_start_s
            ax.plot(t, es.pos_err_m, color=col, lw=1.2, label="horizontal error" if k == 0 else None)
            if es.pos_3sigma_m is not None:
                ax.plot(t, es.pos_3sigma_m, color=col, lw=0.8, ls="--", label="3 sigma (filter)" if k == 0 else None)
        ax.set_yscale("log")
        ax.set_ylim(0.1, None)
        ax.set_ylabel(f"{f}\nerror (m)")
        ax.grid(True, which="both", alpha=0.25)
        if i == 0:
            ax.legend(fontsize=7, loc="upper left", ncol=3)
            ax.set_title(f"Horizontal position error in {length_s:g} s GPS outages ({group}) with each filter's 3-sigma bound")
    axes[-1].set_xlabel("time since recording start (s)")
    fig.savefig(path)


def plot_metric_bars(study: Study, path: Path) -> None:
    sets = [(g, length) for g, length, _ in study.groups()]
    filters = [f for f in study.filters if study.results[f].error is None]
    metrics = [
        ("vel_rmse_kmh", "velocity RMSE (km/h)"),
        ("pos_max_m_rms", "max horizontal error, RMS over outages (m)"),
        ("pos_end_m_median", "horizontal error at end, median (m)"),
        ("drift_pct_median", "drift, % of distance (median)"),
    ]
    fig = _figure(11.0, 7.5)
    axes = fig.subplots(2, 2).ravel()
    width = 0.8 / max(1, len(filters))
    x = np.arange(len(sets))
    for ax, (key, label) in zip(axes, metrics, strict=False):
        for j, f in enumerate(filters):
            vals = []
            for g, length in sets:
                s = summarize([c.metrics.to_dict() for c in study.cases(g, length, f)])
                vals.append(np.nan if s[key] is None else s[key])
            ax.bar(x + (j - (len(filters) - 1) / 2) * width, vals, width, color=_color(f, study.filters.index(f)), label=f)
        ax.set_xticks(x, [f"{length:g} s\n{g}" for g, length in sets], fontsize=8)
        ax.set_yscale("log")
        ax.set_title(label, fontsize=10)
        ax.grid(True, axis="y", which="both", alpha=0.25)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(filters), 10), fontsize=8)
    fig.suptitle("Outage metrics per filter (log scale; lower is better)")
    fig.savefig(path)


def write_report(study: Study, out_dir: str | Path) -> Path:
    """Write every plot and ``report.md`` into ``out_dir``; returns the Markdown path."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    inp = study.inputs
    lines = [
        f"# GPS-outage study: {Path(inp.path).name}",
        "",
        f"Made by `navd evaluate`: {len(study.windows)} simulated outages, filters {', '.join(study.filters)}; "
        f"configuration from {inp.config_source}; seed {inp.config.engine.seed}; "
        f"{inp.t_end_s - inp.t_start_s:.0f} s of data with reference. Times are seconds since the recording start. "
        "Method and metric definitions: docs/evaluation.md.",
        "",
        "![metrics](metrics.png)",
        "",
    ]
    plot_metric_bars(study, out / "metrics.png")
    for group, length, _ in study.groups():
        name = set_name(group, length)
        plot_trajectory(study, group, length, out / f"trajectory_{name}.png")
        plot_speed(study, group, length, out / f"speed_{name}.png")
        plot_errors(study, group, length, out / f"errors_{name}.png")
        lines += [
            f"## {length:g} s outages ({group})",
            "",
            f"![trajectory](trajectory_{name}.png)",
            "",
            f"![speed](speed_{name}.png)",
            "",
            f"![errors](errors_{name}.png)",
            "",
        ]
    lines += ["## Tables", "", format_tables(study)]
    md = out / "report.md"
    md.write_text("\n".join(lines), encoding="utf-8")
    return md
