"""Identification reports: PNG plots (matplotlib, Agg backend) and one self-contained HTML page
(`report.html`, every image embedded as base64) per fit.

- friction: measured window levels against the fitted eq. (3) planes per direction and speed
  (paper Fig. 4 / Fig. 7), the 2Q map cells with spreads, residuals against load and speed, and the
  parameters with their 95 % intervals.
- lugre: measured (eq. 1d) against simulated friction over time, and friction against speed
  (hysteresis), with the starting and the fitted parameters.
- frf: Bode magnitude and phase of the measured T_em -> omega_rot response (H1) with the 1-mass and
  2-mass models, coherence, and the inverse 1-mass response used for the J_1m fit (paper Fig. 5).
- population (`fit friction --per-log`): the per-log table and each eq. (3) parameter over the
  units, the flagged units marked (`identification.population`).
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from .static_map import QuadrantFit


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend (reports never open a window)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, outdir: Path, name: str, dpi: int = 110) -> tuple[str, str]:
    """Save a figure as PNG in `outdir`, close it, return (file name, base64 data) for embedding."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    data = buf.getvalue()
    (outdir / name).write_bytes(data)
    pyplot().close(fig)
    return name, base64.b64encode(data).decode("ascii")


#: fits a 1366 px laptop screen: the page is at most 1280 px wide, images scale down to it, wide
#: tables scroll inside their own box instead of widening the page
_CSS = ("body{font-family:sans-serif;max-width:1280px;margin:auto;padding:0 1em;line-height:1.35}"
        "h1{font-size:1.5em}h2{font-size:1.2em;margin-top:1.4em}h3{font-size:1.05em}"
        ".verdict{font-size:1.1em;background:#eef5ee;border-left:5px solid #4a4;padding:.6em 1em}"
        ".scroll{overflow-x:auto;max-width:100%}"
        "table{border-collapse:collapse;font-size:.92em}td,th{border:1px solid #bbb;padding:3px 8px;"
        "text-align:right}td:first-child,th:first-child{text-align:left}"
        "figure{margin:.8em 0}img{max-width:100%;height:auto}figcaption{font-size:.9em;color:#444}")


class Report:
    """One self-contained HTML page (`report.html`: every image inline as base64, so it works
    offline as one file; the PNGs are also saved next to it). The page opens with the verdict,
    then the blocks in the order they were added (the first one the before/after table)."""

    def __init__(self, outdir: str | Path, title: str, verdict: str = ""):
        self.out = Path(outdir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.title = title
        self.verdict = verdict
        self.parts: list[str] = []

    def section(self, head: str, body: str = "", level: int = 2) -> None:
        """A heading (none if empty) and a block of HTML (already escaped)."""
        self.parts.append((f"<h{level}>{html.escape(head)}</h{level}>" if head else "") + body)

    def text(self, s: str) -> None:
        self.parts.append(f"<p>{html.escape(s)}</p>")

    def table(self, header: list[str], rows: list[list], head: str = "", level: int = 2) -> None:
        self.section(head, _table(header, rows), level)

    def figure(self, fig, name: str, caption: str = "", dpi: int = 100) -> None:
        """A matplotlib figure: saved as `name` and inlined."""
        self.image(*save_figure(fig, self.out, name, dpi=dpi), caption)

    def image(self, name: str, b64: str, caption: str = "") -> None:
        """A PNG already saved as `name` (base64 `b64`), inlined."""
        cap = f"<figcaption>{html.escape(caption)}</figcaption>" if caption else ""
        self.parts.append(f"<figure><img alt='{html.escape(name)}' src='data:image/png;base64,{b64}'>{cap}</figure>")

    def write(self) -> Path:
        verdict = f"<p class='verdict'>{html.escape(self.verdict)}</p>" if self.verdict else ""
        page = ["<!doctype html><html><head><meta charset='utf-8'>"
                "<meta name='viewport' content='width=device-width, initial-scale=1'>",
                f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head><body>",
                f"<h1>{html.escape(self.title)}</h1>", verdict, *self.parts, "</body></html>"]
        path = self.out / "report.html"
        path.write_text("\n".join(page), encoding="utf-8")
        return path


def _page(outdir: Path, title: str, sections: list[tuple[str, str]], images: list[tuple[str, str, str]],
          verdict: str = "") -> Path:
    """A fit's page: the verdict, the tables (sections), then the figures (already saved)."""
    rep = Report(outdir, title, verdict)
    for head, body in sections:
        rep.section(head, body)
    for cap, name, b64 in images:
        rep.image(name, b64, cap)
    return rep.write()


def _table(header: list[str], rows: list[list]) -> str:
    def cell(v):
        return f"{v:.4g}" if isinstance(v, float) else html.escape(str(v))

    h = "".join(f"<th>{html.escape(x)}</th>" for x in header)
    b = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<div class='scroll'><table><tr>{h}</tr>{b}</table></div>"


# ---------------------------------------------------------------------------------------------------
def friction_report(outdir, windows, fit, smap, title: str = "Static friction identification") -> Path:
    plt = pyplot()
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    images = []
    om = np.array([w.omega for w in windows])
    F = np.array([w.F for w in windows])
    y = np.array([w.T_fs for w in windows])
    spread = np.array([w.spread for w in windows])

    # Fig. 4 / 7: level against load per direction, coloured by speed, with the fitted lines (a 4Q
    # map: against the signed load, with the per-quadrant eq. 3)
    signed = smap.signed
    load = (lambda a: a) if signed else np.abs
    model = QuadrantFit(smap.quadrants, {}, {}, []) if signed and smap.quadrants else fit
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    cmap = plt.get_cmap("viridis")
    speeds = np.unique(np.round(np.abs(smap.omega), 6))
    for ax, sgn in ((axes[0], 1), (axes[1], -1)):
        m = np.sign(om) == sgn
        sc = ax.scatter(load(F[m]), y[m], c=np.abs(om[m]), cmap=cmap, s=14, zorder=3,
                        vmin=0, vmax=max(np.abs(om).max(), 1e-9))
        ax.errorbar(load(F[m]), y[m], yerr=spread[m], fmt="none", ecolor="0.7", zorder=2)
        Fg = np.linspace(min(F.min(), 0.0) if signed else 0.0, max(np.abs(F).max(), 1.0), 50)
        for s in speeds:
            ax.plot(Fg, model.predict(sgn * max(s, 1e-12) * np.ones_like(Fg), Fg),
                    color=cmap(s / max(np.abs(om).max(), 1e-9)), lw=1)
        ax.set_title(f"omega_rot {'>= 0' if sgn > 0 else '< 0'}")
        ax.set_xlabel("F_r (N)" if signed else "|F_r| (N)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("T_fs (Nm)")
    fig.colorbar(sc, ax=axes, label="|omega_rot| (rad/s)")
    images.append(("Measured window levels (points, bars: sample spread) and eq. (3) fit (lines per "
                   f"speed{', per quadrant' if signed else ''}); paper Fig. 4 / Fig. 7",
                   *save_figure(fig, out, "friction_map.png")))

    # residuals
    r = y - fit.predict(om, F)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True)
    for ax, x, lab in ((axes[0], np.abs(F), "|F_r| (N)"), (axes[1], np.abs(om), "|omega_rot| (rad/s)")):
        for sgn, c in ((1, "C0"), (-1, "C3")):
            m = np.sign(om) == sgn
            ax.plot(x[m], r[m] * 1e3, "o", ms=3, color=c, label="omega >= 0" if sgn > 0 else "omega < 0")
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel(lab)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("residual (mNm)")
    axes[0].legend()
    images.append(("Window residuals of the eq. (3) fit", *save_figure(fig, out, "friction_residuals.png")))

    # map cells
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    for ax, d in ((axes[0], "pos"), (axes[1], "neg")):
        for i, s in enumerate(smap.omega):
            meas = smap.measured[d][i]
            ax.errorbar(smap.F[meas], smap.T[d][i][meas], yerr=smap.spread[d][i][meas], marker="s",
                        ms=4, capsize=2, label=f"{s:.3g} rad/s")
        ax.set_title(f"{'4Q' if signed else '2Q'} map, {d}")
        ax.set_xlabel("F_r (N)" if signed else "|F_r| (N)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("T_fs (Nm)")
    axes[1].legend(fontsize=7)
    images.append((f"{'4Q' if signed else '2Q'} static map cells (mean, spread) as stored in [friction_map]",
                   *save_figure(fig, out, "friction_cells.png")))

    # parameters with CIs (relative to the estimate)
    names = list(fit.params)
    fig, ax = plt.subplots(figsize=(7, 3))
    for k, name in enumerate(names):
        v = fit.params[name]
        lo, hi = fit.ci95[name]
        s = abs(v) if v != 0 else 1.0
        ax.errorbar([k], [1.0], yerr=[[(v - lo) / s], [(hi - v) / s]], fmt="o", capsize=4)
    ax.set_xticks(range(len(names)), names)
    ax.set_ylabel("estimate / itself, 95 % CI")
    ax.grid(alpha=0.3)
    images.append(("Relative 95 % confidence intervals", *save_figure(fig, out, "friction_ci.png")))

    rows = [[k, fit.params[k], fit.ci95[k][0], fit.ci95[k][1], fit.se[k]] for k in names]
    met = fit.metrics()
    sections = [("Parameters (eq. 3)", _table(["parameter", "value", "CI low", "CI high", "std err"], rows)),
                ("Fit metrics", _table(["metric", "value"], [[k, v] for k, v in met.items()])),
                ("Notes", "<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in fit.notes) + "</ul>")]
    verdict = f"eq. (3) fitted to {len(windows)} constant-speed windows: residual RMS {fit.rmse:.4g} Nm"
    return _page(out, title, sections, images, verdict)


# ---------------------------------------------------------------------------------------------------
def lugre_report(outdir, fit, title: str = "LuGre dynamic friction identification") -> Path:
    plt = pyplot()
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    images = []
    fig, ax = plt.subplots(figsize=(11, 3.8))
    ax.plot(fit.t, fit.T_meas, lw=0.8, label="measured (eq. 1d, low-passed)")
    ax.plot(fit.t, fit.T_start, lw=0.8, alpha=0.7, label="start parameters")
    ax.plot(fit.t, fit.T_model, lw=0.8, label="fitted LuGre")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("T_f (Nm)")
    ax.legend()
    ax.grid(alpha=0.3)
    images.append(("Friction torque: measured against simulated", *save_figure(fig, out, "lugre_time.png")))
    res = fit.T_meas - fit.T_model
    fig, ax = plt.subplots(figsize=(11, 2.8))
    ax.plot(fit.t, res * 1e3, lw=0.6)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("residual (mNm)")
    ax.grid(alpha=0.3)
    images.append(("Simulation-error residual", *save_figure(fig, out, "lugre_residual.png")))
    rows = [[k, v, fit.ci95[k][0], fit.ci95[k][1]] for k, v in fit.params.items()]
    rows += [[k, v, "fixed", ""] for k, v in fit.fixed.items()]
    sections = [("Parameters (eq. 2)", _table(["parameter", "value", "CI low", "CI high"], rows)),
                ("Fit", _table(["metric", "value"], [["rmse (Nm)", fit.rmse], ["rmse at start", fit.rmse_start],
                                                     ["samples", fit.n], ["tau_int", fit.tau_int]])),
                ("Notes", "<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in fit.notes) + "</ul>")]
    verdict = (f"LuGre parameters (eq. 2) fitted: simulation-error RMS {fit.rmse_start:.4g} Nm at the start, "
               f"{fit.rmse:.4g} Nm fitted")
    return _page(out, title, sections, images, verdict)


# ---------------------------------------------------------------------------------------------------
def frf_report(outdir, res, J_nominal: float | None = None, title: str = "Plant frequency response") -> Path:
    plt = pyplot()
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    images = []
    f = res.f
    sel = (f > 0) & (f <= max(10.0, f[res.used].max() if res.used.any() else 10.0))
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    axes[0].semilogy(f[sel], np.abs(res.H_plant[sel]), "k.", ms=3, label="measured H1")
    axes[1].plot(f[sel], np.degrees(np.angle(res.H_plant[sel])), "k.", ms=3)
    for name, H in res.models.items():
        axes[0].semilogy(f[sel], np.abs(H[sel]), lw=1.2, label=name)
        axes[1].plot(f[sel], np.degrees(np.angle(H[sel])), lw=1.2)
    axes[0].set_ylabel("|omega_rot / T_em| (rad/s/Nm)")
    axes[0].legend()
    axes[1].set_ylabel("phase (deg)")
    axes[2].plot(f[sel], res.coh_plant[sel], label="T_em -> omega_rot")
    axes[2].plot(f[sel], res.coh_1m[sel], label="net torque (1-mass)")
    axes[2].set_ylabel("coherence")
    axes[2].set_xlabel("f (Hz)")
    axes[2].legend()
    for a in axes:
        a.grid(alpha=0.3)
    images.append(("Bode plot of the plant with the 1-mass and 2-mass models (paper Fig. 5)",
                   *save_figure(fig, out, "frf_bode.png")))
    fig, ax = plt.subplots(figsize=(9, 3.5))
    u = res.used
    w = 2 * np.pi * f[u]
    Z = 1.0 / res.H_1m[u]
    ax.plot(f[u], Z.imag, "k.", ms=4, label="Im(1/H) measured")
    ax.plot(f[u], res.J_1m * w - res.k_eq / w, lw=1.2, label=f"fit J_1m = {res.J_1m:.4g} kg m^2")
    if J_nominal:
        ax.plot(f[u], J_nominal * w - res.k_eq / w, "--", lw=1, label=f"nominal J_1m = {J_nominal:.4g}")
    ax.set_xlabel("f (Hz)")
    ax.set_ylabel("Nm s/rad")
    ax.legend()
    ax.grid(alpha=0.3)
    images.append(("Inverse 1-mass response (net torque -> omega_rot) and the J_1m fit",
                   *save_figure(fig, out, "frf_inertia.png")))
    rows = [["J_1m (kg m^2)", res.J_1m, res.ci95_J[0], res.ci95_J[1]],
            ["b_eq (Nms/rad)", res.b_eq, "", ""], ["k_eq (Nm/rad)", res.k_eq, "", ""],
            ["k_lm (N/m)", res.k_lm, "", ""], ["d_lm (Ns/m)", res.d_lm, "", ""]]
    if res.column:
        rows += [[k, v, "", ""] for k, v in res.column.items()]
    me = [[k, res.model_error(k)] for k in res.models]
    sections = [("Fitted", _table(["quantity", "value", "CI low", "CI high"], rows)),
                ("Model error (median relative |H| error, coherent bins)", _table(["model", "error"], me)),
                ("Notes", "<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in res.notes) + "</ul>")]
    verdict = f"J_1m = {res.J_1m:.4g} kg m^2 (95 % CI {res.ci95_J[0]:.4g} .. {res.ci95_J[1]:.4g})"
    return _page(out, title, sections, images, verdict)


# ---------------------------------------------------------------------------------------------------
def population_report(outdir, pop, table: tuple[list[str], list[list]] | None = None,
                      title: str = "Friction per log: the population") -> Path:
    """`fit friction --per-log --report`: the per-log table and, per parameter of the population
    (`identification.population`), a box of the units' values with each unit as a point, the band
    median +- 3.5 robust sigma (at least the fits' resolution) shaded and the flagged units marked
    in red with their names."""
    from .population import Z_FLAG

    rep = Report(outdir, title, _population_verdict(pop))
    if table is not None:
        rep.table(*table, head="Per log")
    if not pop.formed:
        rep.text(pop.note)
        return rep.write()
    plt = pyplot()
    cols = 3
    rows = -(-len(pop.params) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(11, 3.8 * rows), squeeze=False, layout="constrained")
    jitter = np.random.default_rng(0).uniform(-0.12, 0.12, len(pop.units))  # fixed: the same plot each time
    for ax, s in zip(axes.flat, pop.params, strict=False):
        v = np.asarray(s.values)
        ax.boxplot(v, widths=0.4, showfliers=False)
        ax.axhspan(s.median - Z_FLAG * s.scale, s.median + Z_FLAG * s.scale, color="#4a4", alpha=0.12)
        ax.axhline(s.median, color="#4a4", lw=1)
        ok = np.ones(len(v), bool)
        ok[list(s.flagged)] = False
        ax.plot(1 + jitter[ok], v[ok], "o", color="#333", ms=4)
        ax.plot(1 + jitter[~ok], v[~ok], "o", color="#c22", ms=6)
        if s.flagged:  # named below the axes: points of equal value would stack labels beside them
            ax.set_xlabel("\n".join(f"{pop.units[i]} (z {s.z[i]:.1f})" for i in s.flagged), fontsize=8,
                          color="#c22")
        ax.set_xticks([])
        ax.set_title(f"{s.name}: median {s.median:.4g}, sigma {s.sigma:.2g}", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    for ax in list(axes.flat)[len(pop.params):]:
        ax.set_visible(False)
    rep.figure(fig, "population.png", f"Each unit's eq. (3) parameters (points), their box, the median and the band "
               f"median +- {Z_FLAG:g} max(robust sigma, fit se) (green); red: flagged, {pop.rule}")
    rep.table(["parameter", "median", "robust sigma", "fit se", "flagged"],
              [[s.name, s.median, s.sigma, s.resolution, ", ".join(pop.units[i] for i in s.flagged)]
               for s in pop.params],
              head="Population")
    return rep.write()


def _population_verdict(pop) -> str:
    if not pop.formed:
        return pop.note
    if not pop.flagged_units:
        return f"{len(pop.units)} units, none outside the population"
    return f"{len(pop.units)} units, {len(pop.flagged_units)} outside the population: " + ", ".join(pop.flagged_units)
