"""The plot of a bench run: cable angle, cart speed, true and estimated operator
force, estimated mass (from the simulator's truth and the firmware's signals)."""
from __future__ import annotations

import csv
from pathlib import Path

from firmware.units import DEG


def _columns(path: Path) -> dict[str, list[float]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    out: dict[str, list[float]] = {}
    for key in rows[0] if rows else []:
        try:
            out[key] = [float(r[key]) for r in rows]
        except ValueError:
            continue
    return out


def plot_run(truth_csv: Path, signals_csv: Path, png: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, s = _columns(truth_csv), _columns(signals_csv)
    deg = 1 / DEG
    fig, ax = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    ax[0].plot(t["t_s"], [v * deg for v in t["theta1_rad"]], label="theta1 true")
    ax[0].plot(s["t_s"], [v * deg for v in s["theta1_rad"]], "--", label="theta1 fused")
    ax[0].plot(t["t_s"], [v * deg for v in t["theta2_rad"]], label="theta2 true")
    ax[0].axhspan(-0.25, 0.25, color="0.9")
    ax[0].set_ylabel("cable angle (deg)")
    ax[1].plot(t["t_s"], t["vx_mps"], label="bridge X")
    ax[1].plot(t["t_s"], t["vy_mps"], label="trolley Y")
    ax[1].plot(t["t_s"], [-v for v in t["length_rate_mps"]], label="payload up (winch)")
    ax[1].set_ylabel("speed (m/s)")
    ax[2].plot(t["t_s"], t["f_h_N"], label="operator force along the cable, true")
    ax[2].plot(s["t_s"], s["operator_force_N"], "--", label="estimated (f_H)")
    ax[2].plot(t["t_s"], t["force_x_N"], ":", label="operator force X, true")
    ax[2].set_ylabel("force (N)")
    ax[3].plot(t["t_s"], t["mass_kg"], label="true")
    ax[3].plot(s["t_s"], s["mass_kg"], "--", label="estimated (RLS)")
    ax[3].set_ylabel("mass (kg)")
    ax[3].set_xlabel("time (s)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)
