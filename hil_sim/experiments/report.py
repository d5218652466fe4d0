"""results.json, REPORT.md and the figures (in the manner of the paper's)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from firmware.units import DEG

from .cases import METHODS, MOVE_FROM_M, MOVE_TO_M, ZONES
from .common import Result

RAD2DEG = 1 / DEG


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path.name


def fig_e1(traces, path: Path) -> str:
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for k, L in enumerate((2.5, 1.2)):
        names = {"adaptive": "paper's adaptive law, zeta 0.9", "fixed_gain": "fixed gains tuned for 2.5 m",
                 "intent": "law by intent (shipped)"}
        for ctl, style in (("adaptive", "-"), ("fixed_gain", "--"), ("intent", ":")):
            if (ctl, L) not in traces:
                continue
            tr = traces[(ctl, L)]
            ax[k].plot(tr.t, tr.truth["theta1_rad"] * RAD2DEG, style, label=names[ctl])
        ax[k].axhspan(-0.25, 0.25, color="0.9")
        ax[k].set_title(f"L_p = L_c = {L} m")
        ax[k].set_ylabel("cable angle (deg)")
        ax[k].legend(loc="upper right")
        ax[k].grid(alpha=0.3)
    ax[1].set_xlabel("time (s)")
    return _save(fig, path)


def fig_e2(traces, path: Path) -> str:
    plt = _plt()
    fig, ax = plt.subplots(1, 1, figsize=(9, 4))
    for f, tr in traces.items():
        ax.plot(tr.t, tr.truth["theta1_rad"] * RAD2DEG, label=f"L_c = {f:.1f} L_p")
    ax.axhspan(-0.25, 0.25, color="0.9")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("cable angle (deg)")
    ax.set_title("Large impulse, L_p = 1.25 m, controller length wrong by -20 % / 0 / +20 %")
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path)


def fig_e3(traces, path: Path) -> str:
    plt = _plt()
    traces = dict(traces)
    characteristic = traces.pop("characteristic", None)
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    if characteristic:
        _fig_e3_characteristic(characteristic, path.with_name(path.stem + "_force_speed" + path.suffix))
    for key, tr in traces.items():
        label = (f"{key[1]} m/s, smallest deadband" if isinstance(key, tuple) else f"{key} m/s, deadband 1 deg")
        style = "--" if isinstance(key, tuple) else "-"
        ax[0].plot(tr.t, tr.truth["force_x_N"], style, label=label)
        ax[1].plot(tr.t, tr.truth["vpx_mps"], style, label=label)
        ax[2].plot(tr.t, tr.truth["theta1_rad"] * RAD2DEG, style, label=label)
    ax[0].set_ylabel("operator force (N)")
    ax[1].set_ylabel("payload speed (m/s)")
    ax[2].set_ylabel("cable angle (deg)")
    ax[2].set_xlabel("time (s)")
    ax[0].legend(fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    return _save(fig, path)


def _fig_e3_characteristic(characteristic: dict, path: Path) -> str:
    """Force against speed: the constant force each law needs to hold a speed, per length."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 5))
    lines: dict = {}
    for (law, length, _speed), val in characteristic.items():
        lines.setdefault((law, length), []).extend(val["points"])
    for (law, length), pts in sorted(lines.items()):
        pts = sorted(pts, key=lambda p: p[1])
        ax.plot([p[1] for p in pts], [p[0] for p in pts], "o-" if law == "intent" else "s--",
                label=f"{law} law, L = {length} m")
    ax.plot([0.2, 0.6], [6.0, 18.0], "k*", markersize=12, label="targets (6 N, 18 N)")
    ax.plot([0.2, 0.6], [11.0, 35.0], "kx", markersize=10, label="paper (11 N, 35 N)")
    ax.set_xlabel("speed the force holds (m/s)")
    ax.set_ylabel("constant operator force (N)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def fig_e4(traces, path: Path, title: str = "Autonomous move -0.3 -> +0.3 m") -> str:
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for name, tr in traces.items():
        ax[0].plot(tr.t, tr.truth["x_m"] - (MOVE_FROM_M + MOVE_TO_M) / 2, label=name)
        ax[1].plot(tr.t, tr.truth["theta1_rad"] * RAD2DEG, label=name)
    ax[0].set_ylabel("cart position (m)")
    ax[1].set_ylabel("cable angle (deg)")
    ax[1].set_xlabel("time (s)")
    ax[0].set_title(title)
    ax[0].legend(fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    return _save(fig, path)


def fig_e5(traces, path: Path) -> str:
    plt = _plt()
    tr = traces["float"]
    fig, ax = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    ax[0].plot(tr.t, tr.truth["f_h_N"], label="true operator force (the paper's ATI sensor)")
    ax[0].plot(tr.t, tr.signals["operator_force_N"], alpha=0.7, label="estimated from the load cell (fusion)")
    ax[0].set_ylabel("force (N)")
    ax[0].legend(fontsize=8)
    ax[1].plot(tr.t, tr.truth["vpz_mps"])
    ax[1].set_ylabel("payload vertical speed (m/s)")
    ax[1].set_xlabel("time (s)")
    for a in ax:
        a.grid(alpha=0.3)
    return _save(fig, path)


def fig_e6(data, path: Path) -> str:
    plt = _plt()
    tr, est = data["mass"], data["estimates"]
    fig, ax = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    ax[0].plot(tr.t, tr.signals["tension_N"], lw=0.6)
    ax[0].set_ylabel("load cell f_L (N)")
    for m in METHODS:
        ax[1].plot(tr.t, est[m], label=m, lw=0.9)
    ax[1].axhline(tr.truth["mass_kg"][0], color="k", lw=0.6)
    ax[1].set_ylim(tr.truth["mass_kg"][0] * 0.97, tr.truth["mass_kg"][0] * 1.03)
    ax[1].set_ylabel("estimated mass (kg)")
    ax[1].set_xlabel("time (s)")
    for z, (lo, hi) in ZONES.items():
        for a in ax:
            a.axvspan(lo, hi, color="0.93")
        ax[0].text((lo + hi) / 2, ax[0].get_ylim()[1], f"zone {z}", ha="center", va="top")
    ax[1].legend(fontsize=8)
    return _save(fig, path)


def fig_e7(series, path: Path) -> str:
    plt = _plt()
    fig, ax = plt.subplots(len(series), 1, figsize=(9, 3.2 * len(series)), sharex=True)
    for a, (name, s) in zip(np.atleast_1d(ax), series.items()):
        a.plot(s["t"], s["x"], lw=0.7, label="angle input")
        a.plot(s["t"], s["rate_limiter"], "--", label="rate limiter")
        a.plot(s["t"], s["lowpass"], ":", lw=1.6, label="low-pass, equal attenuation")
        a.set_title(name)
        a.set_ylabel("angle (deg)")
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    np.atleast_1d(ax)[-1].set_xlabel("time (s)")
    return _save(fig, path)


def fig_kalman(traces, path: Path) -> str:
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for model, tr in traces.items():
        ax[0].plot(tr.t, (tr.signals["theta1_rad"] - tr.truth["theta1_rad"]) * RAD2DEG, lw=0.7, label=model)
        rate = np.gradient(tr.truth["theta1_rad"], tr.t)
        ax[1].plot(tr.t, (tr.signals["theta1_dot_radps"] - rate) * RAD2DEG, lw=0.7, label=model)
    ax[0].set_ylabel("angle error (deg)")
    ax[1].set_ylabel("rate error (deg/s)")
    ax[1].set_xlabel("time (s)")
    ax[0].legend()
    for a in ax:
        a.grid(alpha=0.3)
    return _save(fig, path)


FIGURES = {"E1": fig_e1, "E2": fig_e2, "E3": fig_e3, "E4": fig_e4, "E5": fig_e5, "E6": fig_e6,
           "E7": fig_e7, "K": fig_kalman, "S": lambda tr, p: fig_e4(tr, p, "Input-shaped moves")}


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if math.isnan(v):
            return "n/a"
        if math.isinf(v):
            return "never"
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


def markdown(results: list[Result], header: list[str]) -> str:
    lines = ["# Reference experiments: our figures against the paper's", ""] + header + [""]
    summary = []
    for r in results:
        judged = [m for m in r.metrics if m.meets is not None]
        ok = sum(1 for m in judged if m.meets)
        summary.append(f"| {r.id} | {r.title} | {ok} of {len(judged)} |")
    lines += ["| id | experiment | targets met |", "|---|---|---|", *summary, ""]
    for r in results:
        lines += [f"## {r.id}: {r.title}", "", f"Setup: {r.setup}.", ""]
        lines += ["| measure | ours | paper | target | met |", "|---|---|---|---|---|"]
        for m in r.metrics:
            unit = f" {m.unit}" if m.unit and not isinstance(m.ours, (bool, str)) else ""
            target = {"<=": f"<= {_fmt(m.paper)}", ">=": f">= {_fmt(m.paper)}",
                      "qualitative": "as the paper", "": ""}[m.rule]
            met = "" if m.meets is None else ("yes" if m.meets else "**no**")
            note = f" ({m.note})" if m.note else ""
            lines.append(f"| {m.name}{note} | {_fmt(m.ours)}{unit} | {_fmt(m.paper)} | {target} | {met} |")
        lines.append("")
        lines += [p for d in r.discussion for p in (d, "")]
        if r.figure:
            lines += [f"![{r.id}]({r.figure})", ""]
    return "\n".join(lines)


def write(results: list[Result], traces: dict, out: Path, header: list[str], figures: bool = True) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for r in results:
        if figures and r.id in FIGURES:
            r.figure = FIGURES[r.id](traces[r.id], out / f"{r.id}.png")
    (out / "results.json").write_text(json.dumps({r.id: r.as_dict() for r in results}, indent=2,
                                                 default=_json_default) + "\n")
    (out / "REPORT.md").write_text(markdown(results, header) + "\n")


def _json_default(v):
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    if isinstance(v, float):
        return None if math.isnan(v) else ("inf" if math.isinf(v) else v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)
