"""E1 to E7 and the comparisons beyond the paper. Each returns a Result (our
figures against the paper's) and the traces its figure is drawn from."""
from __future__ import annotations

import math

import numpy as np

from drivers.dbc import PERIOD_S
from firmware.config import Config as FwConfig
from firmware.estimation.cable_angle import MagnitudeRateLimiter
from firmware.estimation.vertical import MassEstimator
from firmware.units import DEG

from .common import (
    CM_OFFSET_M,
    Metric,
    Result,
    Trace,
    at_most,
    config,
    damping_from_peaks,
    figure_only,
    lowpass,
    merge,
    rms,
    run,
    scenario,
    settle_time,
    steady_mask,
    swing_peaks,
)

IMPULSE_START_S = 2.0
COOPERATION_AT_S = 0.8


#: the paper's cooperation law (the product ships the law by intent, [cooperation] law)
PAPER = {"cooperation": {"law": "paper"}}


def _cooperation(**sections) -> dict:
    return merge({"pendant_events": [{"at_s": COOPERATION_AT_S, "mode": "cooperation"}]}, sections)


def _impulse(force_N: float, duration_s: float = 0.2) -> list[dict]:
    return [{"kind": "impulse", "start_s": IMPULSE_START_S, "duration_s": duration_s, "force_x_N": force_N}]


def impulse_run(payload_length_m: float, cfg_over: dict | None, seconds: float, force_N: float = 80.0,
                seed: int = 11) -> Trace:
    scn = scenario("impulse", payload_length_m, seconds, seed, **_cooperation(operator=_impulse(force_N)))
    return run(scn, config(cfg_over))


def impulse_measures(tr: Trace) -> dict:
    t, th = tr.t, tr.truth["theta1_rad"]
    peaks = swing_peaks(t, th, IMPULSE_START_S, 0.25 * DEG)
    return {"settle_s": settle_time(t, th, 0.25 * DEG, IMPULSE_START_S),
            "half_swings": len(peaks), "damping": damping_from_peaks(peaks),
            "peak_deg": float(np.max(np.abs(th)) / DEG)}


# --- E1 ---------------------------------------------------------------------------------

def e1(short: bool = False):
    seconds = 8.0 if short else 10.0
    traces, m = {}, {}
    for ctl in ("adaptive", "fixed_gain"):
        for L in (2.5, 1.2):
            tr = impulse_run(L, merge(PAPER, {"horizontal": {"controller": ctl}}), seconds)
            traces[(ctl, L)] = tr
            m[(ctl, L)] = impulse_measures(tr)
    metrics = [
        at_most("settle, adaptive, L = 2.5 m", "s", m[("adaptive", 2.5)]["settle_s"], 2.12),
        at_most("settle, adaptive, L = 1.2 m", "s", m[("adaptive", 1.2)]["settle_s"], 1.59),
        figure_only("settle, fixed gains (tuned 2.5 m), L = 2.5 m", "s",
                    m[("fixed_gain", 2.5)]["settle_s"], 2.35),
        figure_only("settle, fixed gains (tuned 2.5 m), L = 1.2 m", "s",
                    m[("fixed_gain", 1.2)]["settle_s"], 3.45),
    ]
    for key in traces:
        metrics.append(figure_only(f"half-swings above 0.25 deg, {key[0]}, L = {key[1]} m", "",
                                   m[key]["half_swings"]))
        metrics.append(figure_only(f"damping ratio (log decrement), {key[0]}, L = {key[1]} m", "",
                                   m[key]["damping"]))
    # the law by intent (selectable, not the default): an impulse is a push, the payload
    # moves and is then stopped
    for L in (2.5, 1.2):
        tr = impulse_run(L, INTENT, seconds)
        traces[("intent", L)] = tr
        m[("intent", L)] = meas = impulse_measures(tr)
        x = tr.truth["x_m"]
        meas["moved_m"] = float(x[-1] - x[0])
        metrics.append(Metric(f"settle, law by intent (shipped), L = {L} m", "s", meas["settle_s"], 1.5, "<=",
                              bool(meas["settle_s"] <= 1.5),
                              f"the product's target, not a figure of the paper; the payload moved "
                              f"{meas['moved_m']:.2f} m"))
    fixed_short, adaptive_short = m[("fixed_gain", 1.2)], m[("adaptive", 1.2)]
    oscillatory = (fixed_short["half_swings"] >= 3 and adaptive_short["half_swings"] <= 2
                   and fixed_short["settle_s"] > adaptive_short["settle_s"])
    metrics.append(Metric("fixed gains visibly oscillatory at 1.2 m", "", oscillatory,
                          "oscillatory, can go unstable", "qualitative", oscillatory,
                          "it swings through vertical at least twice (3 half-swings above 0.25 deg) where the "
                          "adaptive controller makes at most 2, and settles later (its damping ratio is "
                          "reported above: 0.38 with commissioned sensors, below 0.3 uncalibrated)"))
    discussion = [
        "Impulse: 80 N for 0.2 s on the payload (16 N s) at t = 2 s, cooperation mode, 45 kg; settle "
        "is from the start of the impulse until the simulator's true cable angle stays below 0.25 deg.",
        "The fixed-gain baseline commands a cart velocity proportional to the cable angle, with the "
        "gain for damping 0.7 at 2.5 m and the two-pole 1.5 Hz low-pass that method needs against "
        "cable vibration (it has no rate limiter). At 2.5 m it is well tuned and settles as fast as "
        "ours or faster; at 1.2 m the pendulum is faster, the filter's lag eats its damping and it "
        "swings on, the paper's finding. The adaptive controller recomputes its gains from the "
        "measured length and keeps its damping.",
        "'adaptive' is the paper's law. The shipped law by intent takes the impulse as a push: the "
        "payload moves on (about 0.25 m) and is brought to rest once the let-go is seen (the mean "
        "over release_time_s of the 4 Hz, prefiltered release observer's force below release_ratio "
        "of what holds the speed, about 0.6 s after the shove ends; meanwhile the admittance follows "
        "that mean, not the 1 Hz estimate still holding the shove). The stop starts from the "
        "payload's own state (its positions fitted over 0.2 s) and is as short as the cart can fly "
        "it, one way and within its acceleration limit: 0.77 s at 2.5 m, 0.55 s at 1.2 m, the "
        "payload's lean braking it already. Before these, 1.86 / 1.61 s (a stop of 2.5 sqrt(L/g) "
        "from the observer's late rate); the paper's law walks the cart back after a push, the "
        "law by intent does not.",
    ]
    return Result("E1", "Cooperation: impulse on the payload, adaptive against fixed gains",
                  "L_p = 2.5 m and 1.2 m, zeta = 0.9, omega = 1.5 sqrt(g/L)", metrics, discussion,
                  extra={f"{k[0]}@{k[1]}": v for k, v in m.items()}), traces


# --- E2 ---------------------------------------------------------------------------------

def e2(short: bool = False):
    seconds = 8.0 if short else 12.0
    factors = (0.8, 1.0, 1.2)
    traces, m = {}, {}
    for f in factors:
        tr = impulse_run(1.25, {"horizontal": {"gain_length_factor": f}}, seconds, force_N=150.0, seed=12)
        traces[f] = tr
        meas = impulse_measures(tr)
        tail = tr.t >= tr.t[-1] - 2.0
        meas["tail_max_deg"] = float(np.max(np.abs(tr.truth["theta1_rad"][tail])) / DEG)
        m[f] = meas
    metrics = []
    for f in factors:
        metrics.append(figure_only(f"settle, L_c = {f:.1f} L_p", "s", m[f]["settle_s"]))
        metrics.append(figure_only(f"half-swings above 0.25 deg, L_c = {f:.1f} L_p", "", m[f]["half_swings"]))
    for f in (0.8, 1.2):
        ok = math.isfinite(m[f]["settle_s"]) and m[f]["tail_max_deg"] < 0.25 and m[f]["half_swings"] <= 4
        metrics.append(Metric(f"returns to vertical without sustained oscillation, L_c = {f:.1f} L_p", "",
                              ok, "returns to vertical smoothly", "qualitative", ok,
                              f"settles, at most 4 half-swings, last 2 s below 0.25 deg "
                              f"(max {m[f]['tail_max_deg']:.3f} deg)"))
    discussion = [
        "Large impulse (150 N for 0.2 s) at L_p = 1.25 m; the controller computes its gains for a "
        "length 20 % shorter or longer than the real one (horizontal.gain_length_factor), the error "
        "a wrong centre-of-mass offset or a badly calibrated winch would make.",
        "The closed loop stays stable and well damped either way: the poles move but stay in the "
        "left half-plane (a gain computed for the wrong length is still a valid pole placement for a "
        "nearby length).",
    ]
    return Result("E2", "Cooperation: impulse with a wrong cable length in the controller",
                  "L_p = 1.25 m, L_c = 0.8, 1.0, 1.2 L_p, zeta = 0.9", metrics, discussion,
                  extra={str(k): v for k, v in m.items()}), traces


# --- E3 ---------------------------------------------------------------------------------

def person(axis: str, speed: float, start_s: float, duration_s: float, max_force_N: float = 90.0,
           arm: bool = False) -> dict:
    """A person who pushes to get and hold a speed: by default a force source
    (proportional and integral on the speed error he saw 0.15 s ago); with ``arm``
    he moves the payload through a compliant arm (hil_sim/operator_model.py ``arm``:
    400 N/m, 25 N s/m, hand brought to the speed at 0.8 Hz, a small correction 0.15 s
    late). Float (E5) uses the arm; the horizontal cases and tests still the force
    source (the arm along X overshoots against the cooperation controller: not
    settled there yet)."""
    if arm:
        return {"kind": "arm", "start_s": start_s, "duration_s": duration_s,
                f"speed_{axis}_mps": speed, "max_force_N": max_force_N, "delay_s": 0.15}
    return {"kind": "hold_speed", "start_s": start_s, "duration_s": duration_s,
            f"speed_{axis}_mps": speed, "gain_Nspm": 50.0, "integral_gain_Nspm_per_s": 120.0,
            "max_force_N": max_force_N, "delay_s": 0.15}


def steady_push(speed: float, cfg_over: dict | None, short: bool, seed: int = 13) -> tuple[Trace, float]:
    """The operator pushes the payload along X to hold ``speed``; the mean force he
    needs while the payload holds it (within 5 %)."""
    push_s = 3.6 if speed > 0.4 else 5.0
    if short:
        push_s -= 0.6
    start_x = 0.3 if speed > 0.4 else 1.0
    scn = scenario("steady_push", 1.25, 2.0 + push_s + 2.0, seed,
                   **_cooperation(gantry={"x_m": start_x}, operator=[person("x", speed, 2.0, push_s)]))
    tr = run(scn, config(cfg_over))
    mask = steady_mask(tr.t, tr.truth["vpx_mps"], speed, 2.0, 2.0 + push_s)
    force = float(np.mean(np.abs(tr.truth["force_x_N"][mask]))) if mask.any() else math.nan
    return tr, force


def untouched_drift(deadband_deg: float, seconds: float, seed: int = 14) -> dict:
    """Nobody touches the payload: how far the cart creeps and how much it and the
    cable move, with this deadband on the fused angle."""
    scn = scenario("untouched", 1.25, seconds, seed, **_cooperation())
    # uncalibrated: what the deadband must cover without commissioning (the Hall offsets)
    tr = run(scn, config(merge(PAPER, {"angle_processing": {"deadband_deg": deadband_deg}}), calibrated=False))
    after = tr.t >= COOPERATION_AT_S + 1.0
    x = tr.truth["x_m"][after]
    return {"deadband_deg": deadband_deg, "drift_m": float(abs(x[-1] - x[0])),
            "drift_mps": float(abs(x[-1] - x[0]) / (tr.t[after][-1] - tr.t[after][0])),
            "cart_speed_rms_mps": rms(tr.truth["vx_mps"][after]),
            "angle_rms_deg": rms(tr.truth["theta1_rad"][after]) / DEG}


ASSIST_GAIN = 8.0
INTENT = {"cooperation": {"law": "intent"}}


def holding_speed(cfg_over: dict | None, length_m: float, force_N: float, seed: int = 13) -> float:
    """The payload speed a constant force on it holds in the end: ``force_N`` for 4 s from
    rest; the speed's means over three windows 1 s apart, extrapolated to where a
    first-order response goes (Aitken: v_inf = (v1 v3 - v2^2) / (v1 + v3 - 2 v2)); the
    last window's mean when the speed no longer changes, or when its steps do not shrink
    clearly (by 0.8 a window at most: a series that has not begun to converge, a force just
    past the deadband whose estimate still swings with the pendulum, extrapolates to
    anything). (The law by intent approaches its speed with the time constant m / B, 2 s on
    45 kg, and the workspace ends first.)"""
    ops = [{"kind": "steady", "start_s": 2.0, "duration_s": 4.0, "force_x_N": force_N}]
    scn = scenario("holding_speed", length_m, 6.0, seed, **_cooperation(gantry={"x_m": 0.3}, operator=ops))
    tr = run(scn, config(cfg_over))
    t, v = tr.t, tr.truth["vpx_mps"]
    return first_order_limit(*(float(np.mean(v[(t >= a) & (t < a + 0.5)])) for a in (3.5, 4.5, 5.5)))


def first_order_limit(v1: float, v2: float, v3: float) -> float:
    """Where three equally spaced samples of a first-order approach go (Aitken), or the
    last of them when they no longer change or their steps do not shrink by 0.8 at least."""
    den = v1 + v3 - 2 * v2
    converging = (v2 - v1) * (v3 - v2) > 0.0 and abs(v3 - v2) <= 0.8 * abs(v2 - v1)
    if abs(v3 - v2) < 0.01 * abs(v3) or abs(den) < 1e-4 or not converging:
        return v3
    return (v1 * v3 - v2 * v2) / den


def force_for_speed(cfg_over: dict | None, length_m: float, speed: float,
                    per_speed: tuple[float, float]) -> tuple[float, list]:
    """The constant force that holds ``speed``: two forces ``per_speed`` x speed around
    it, the speed each holds, interpolated on the law's force-against-speed line."""
    points = [(k * speed, holding_speed(cfg_over, length_m, k * speed)) for k in per_speed]
    (f1, v1), (f2, v2) = points
    return (f1 + (speed - v1) * (f2 - f1) / (v2 - v1) if v2 != v1 else math.nan), points
DRIFT_LIMIT_MPS = 0.002     # 12 cm a minute: nobody would call that standing still
SPEED_RMS_LIMIT_MPS = 0.003  # a cart that jitters visibly


def e3(short: bool = False, cfg_over: dict | None = None, name: str = "E3"):
    traces, forces = {}, {}
    shipped = cfg_over
    cfg_over = merge(PAPER, cfg_over or {})  # the paper's experiment: its law
    for v in (0.2, 0.6):
        traces[v], forces[v] = steady_push(v, cfg_over, short)
    candidates = (1.0, 0.5, 0.25, 0.1) if short else (1.0, 0.75, 0.5, 0.35, 0.25, 0.15, 0.1, 0.05, 0.0)
    seconds = 10.0 if short else 30.0
    search = [untouched_drift(db, seconds) for db in candidates]
    good = [s for s in search if s["drift_mps"] <= DRIFT_LIMIT_MPS and s["cart_speed_rms_mps"] <= SPEED_RMS_LIMIT_MPS]
    smallest = min((s["deadband_deg"] for s in good), default=math.nan)
    low = {}
    if math.isfinite(smallest):
        over = merge(cfg_over or {}, {"angle_processing": {"deadband_deg": smallest}})
        for v in (0.2, 0.6):
            traces[("low", v)], low[v] = steady_push(v, over, short)
    # the paper's experiment on its law, a figure: at this length its law needs m g K_v /
    # K_theta per m/s (the design tension of E1 against E3); E3 is judged on the shipped law
    paper_note = "the paper's law and a person; judged on the shipped law below"
    metrics = [figure_only("operator force at 0.2 m/s", "N", forces[0.2], 11.0, note=paper_note),
               figure_only("operator force at 0.6 m/s", "N", forces[0.6], 35.0, note=paper_note),
               figure_only("smallest deadband without drift or oscillation, untouched", "deg", smallest,
                           note=f"drift <= {DRIFT_LIMIT_MPS * 1000:.0f} mm/s and cart speed RMS <= "
                                f"{SPEED_RMS_LIMIT_MPS * 1000:.0f} mm/s over {seconds - 1.8:.0f} s")]
    for v in (0.2, 0.6):
        if v in low:
            metrics.append(figure_only(f"operator force at {v} m/s with the smallest deadband", "N", low[v]))
    # beyond the paper: the operator's intent as a speed (assist gain) on top of its law
    assist = {}
    if not short:
        over = merge(cfg_over or {}, {"horizontal": {"assist_gain_mps_per_rad": ASSIST_GAIN}})
        for v in (0.2, 0.6):
            traces[("assist", v)], assist[v] = steady_push(v, over, short)
            metrics.append(figure_only(f"operator force at {v} m/s, assist gain {ASSIST_GAIN:g} m/s/rad", "N",
                                       assist[v]))
        settle = impulse_measures(impulse_run(1.2, over, 10.0))["settle_s"]
        metrics.append(figure_only(f"E1 settle at 1.2 m, assist gain {ASSIST_GAIN:g} m/s/rad", "s", settle, 1.59))
    # both laws at both lengths: the constant force that holds each speed (issue targets
    # 6 N at 0.2 m/s and 18 N at 0.6 m/s)
    characteristic = {}
    if not short:
        for law, over, per_speed in (("paper", PAPER, (55.0, 100.0)), ("intent", INTENT, (15.0, 30.0))):
            for L in (1.25, 2.5):
                for v in (0.2, 0.6):
                    f, pts = force_for_speed(merge(shipped or {}, over), L, v, per_speed)
                    characteristic[(law, L, v)] = {"force_N": f, "points": pts}
                    target = 6.0 if v < 0.4 else 18.0
                    name_ = f"constant force holding {v} m/s, {law} law, L = {L} m"
                    if law == "intent":  # the shipped law, held to the product's targets
                        # (a force at or below the deadband cannot hold a speed: a measurement
                        # gone wrong, not a target met)
                        metrics.append(Metric(name_, "N", f, target, "<=", bool(1.0 < f <= target),
                                              "the product's target, not a figure of the paper"))
                        if L == 1.25:  # and to the paper's figures, on the paper's length
                            paper_f = 11.0 if v < 0.4 else 35.0
                            metrics.append(at_most(f"operator force at {v} m/s, shipped law (E3 as judged)",
                                                   "N", f, paper_f, "constant force, L = 1.25 m"))
                    else:
                        metrics.append(figure_only(name_, "N", f, note=f"against the product's {target:g} N"))
        traces["characteristic"] = characteristic
    discussion = [
        "E3 is judged on the shipped law (the law by intent, below): the constant force that holds "
        "0.2 and 0.6 m/s at the paper's 1.25 m against the paper's 11 and 35 N. The first two "
        "figures are the paper's experiment on the paper's law, which at 1.25 m cannot meet them "
        "and E1 both (next paragraphs).",
        "A person pushes the 45 kg payload along X to reach and hold the speed (proportional and "
        "integral on the speed error he saw 0.15 s before, as a person who pushes harder until he "
        "gets the speed); the force is the mean of the simulator's true operator force while the "
        "payload holds the speed within 5 %.",
        "The deadband search leaves the payload alone in cooperation mode and watches the cart: the "
        "simulated Hall sensors carry their datasheet offset (0.23 deg after homing), which is the "
        "zero error the fused angle lives with.",
        "The paper's law cannot meet both E1 and E3 (SPEC 5, design tensions): at steady speed v the "
        "cable must hold theta = theta_db + (K_v / K_theta) v, about 1 deg + 2.2 deg at 0.2 m/s with "
        "the gains that settle E1, which is 20 N on 45 kg. Adding the operator's intent as a speed "
        "(assist gain times the deadbanded angle, the cart pulled towards it instead of towards "
        "zero) cuts the force, but after an impulse the cart coasts on that intent and the cable "
        "settles later: the figures above with the assist gain show both sides. The person-based "
        "figures and the deadband search are the paper's law's (the paper's experiment).",
        "Both laws at both lengths (beyond the paper): a constant force on the payload for 4 s, the "
        "speed it holds (extrapolated as a first-order response from three windows 1 s apart), "
        "two forces interpolated at each speed (figure E3_force_speed.png). The paper's law needs m g K_v / K_theta per m/s, "
        "more on a short cable: its 11 / 35 N fit about 2.5 m. The law by intent "
        "([cooperation] law = \"intent\": an observer of the operator's force from the cable "
        "dynamics, an admittance m v' + B v = F on it, the sway damped around the lean the push "
        "holds) needs F_db + B v at every length and meets the 6 / 18 N targets. It is the shipped "
        "law. Its E1 is in E1; the simulated person does not settle against it (he oscillates about "
        "his speed: README), which is why its E3 is measured with constant forces.",
    ]
    return Result(name, "Cooperation: operator force for steady motion", "45 kg, L_p = 1.25 m",
                  metrics, discussion, extra={"deadband_search": search,
                                              "characteristic": {f"{k[0]}@{k[1]}@{k[2]}": val
                                                                 for k, val in characteristic.items()}}), traces


# --- E4 and input shaping -------------------------------------------------------------------

MOVE_AT_S = 2.0
MOVE_FROM_M, MOVE_TO_M = 1.35, 1.95   # -0.3 -> +0.3 m about the middle of the gantry


def autonomous_move(cfg_over: dict | None, seconds: float, seed: int = 15) -> Trace:
    scn = scenario("autonomous_move", 1.25, seconds, seed,
                   gantry={"x_m": MOVE_FROM_M},
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "autonomous"},
                                   {"at_s": MOVE_AT_S, "target_x_m": MOVE_TO_M}])
    return run(scn, config(cfg_over))


def move_measures(tr: Trace) -> dict:
    t, x, th = tr.t, tr.truth["x_m"], tr.truth["theta1_rad"]
    step = MOVE_TO_M - MOVE_FROM_M
    after = t >= MOVE_AT_S
    progress = (x - MOVE_FROM_M) / step
    reach = np.nonzero(after & (progress >= 0.95))[0]
    arrive = settle_time(t, x - MOVE_TO_M, 0.01, MOVE_AT_S)
    return {"response95_s": float(t[reach[0]] - MOVE_AT_S) if len(reach) else math.inf,
            "overshoot_pct": float(max(0.0, (np.max(x[after]) - MOVE_TO_M) / step * 100)),
            "angle_below_2deg_s": settle_time(t, th, 2 * DEG, MOVE_AT_S),
            "angle_rms_deg": rms(th[after & (t < MOVE_AT_S + 8.0)]) / DEG,
            "within_1cm_s": arrive,
            "residual_sway_deg": float(np.max(np.abs(th[t >= MOVE_AT_S + 6.0])) / DEG)
            if (t >= MOVE_AT_S + 6.0).any() else math.nan}


E4_CASES = {"zeta 0.9": {"horizontal": {"zeta": 0.9}},
            "zeta 0.4": {"horizontal": {"zeta": 0.4}},
            "no angle feedback": {"horizontal": {"autonomous_angle_feedback": False}}}
E4_PAPER = {"zeta 0.9": (3.74, 0.8, 1.49, 1.72), "zeta 0.4": (3.79, 8.6, 2.83, 2.73),
            "no angle feedback": (2.71, 0.6, math.inf, 13.28)}


def e4(short: bool = False):
    seconds = 10.0 if short else 12.0
    traces = {k: autonomous_move(over, seconds) for k, over in E4_CASES.items()}
    m = {k: move_measures(tr) for k, tr in traces.items()}
    metrics = []
    for k in E4_CASES:
        p = E4_PAPER[k]
        if k == "zeta 0.9":
            metrics += [at_most("95 % response, zeta 0.9", "s", m[k]["response95_s"], p[0]),
                        at_most("overshoot, zeta 0.9", "%", m[k]["overshoot_pct"], p[1]),
                        figure_only("angle below 2 deg after, zeta 0.9", "s", m[k]["angle_below_2deg_s"], p[2]),
                        at_most("angle RMS, zeta 0.9", "deg", m[k]["angle_rms_deg"], p[3])]
        else:
            metrics += [figure_only(f"95 % response, {k}", "s", m[k]["response95_s"], p[0]),
                        figure_only(f"overshoot, {k}", "%", m[k]["overshoot_pct"], p[1]),
                        figure_only(f"angle below 2 deg after, {k}", "s", m[k]["angle_below_2deg_s"],
                                    "never" if math.isinf(p[2]) else p[2]),
                        figure_only(f"angle RMS, {k}", "deg", m[k]["angle_rms_deg"], p[3])]
    z9, z4, na = m["zeta 0.9"], m["zeta 0.4"], m["no angle feedback"]
    tradeoff = (z9["angle_rms_deg"] < z4["angle_rms_deg"] < na["angle_rms_deg"]
                and z9["angle_below_2deg_s"] < z4["angle_below_2deg_s"] < na["angle_below_2deg_s"])
    metrics.append(Metric("trade-off as in the paper", "", tradeoff,
                          "less sway with more damping, most without angle feedback", "qualitative",
                          tradeoff, "angle RMS and time to stay below 2 deg grow from zeta 0.9 to 0.4 to "
                                    "no angle feedback"))
    discussion = [
        "Move of the bridge from -0.3 to +0.3 m (x = 1.35 -> 1.95 m) at t = 2 s in autonomous mode, "
        "target through the 0.8 s first-order low-pass, L_p = 1.25 m, omega = 1.5 sqrt(g/L), p1 = omega; "
        "angle RMS over the 8 s from the start of the move.",
        "No angle feedback keeps K_x and K_v of the zeta 0.9 design and drops K_theta and K_theta_p.",
    ]
    return Result("E4", "Autonomous move with sway damping", "x -0.3 -> +0.3 m, tau = 0.8 s", metrics,
                  discussion, extra=m), traces


SHAPED_CASES = {"paper, zeta 0.9": {},
                "ZV shaper + paper's law": {"horizontal": {"reference_shaper": "zv"}},
                "ZVD shaper + paper's law": {"horizontal": {"reference_shaper": "zvd"}},
                "ZV shaper, no angle feedback": {"horizontal": {"reference_shaper": "zv",
                                                                "autonomous_angle_feedback": False}},
                "ZVD shaper, no angle feedback": {"horizontal": {"reference_shaper": "zvd",
                                                                 "autonomous_angle_feedback": False}}}


def shaping(short: bool = False):
    seconds = 10.0 if short else 12.0
    cases = SHAPED_CASES if not short else {k: SHAPED_CASES[k] for k in
                                            ("paper, zeta 0.9", "ZV shaper + paper's law",
                                             "ZVD shaper, no angle feedback")}
    traces = {k: autonomous_move(over, seconds) for k, over in cases.items()}
    m = {k: move_measures(tr) for k, tr in traces.items()}
    metrics = []
    for k in cases:
        metrics += [figure_only(f"within 1 cm of the target after, {k}", "s", m[k]["within_1cm_s"]),
                    figure_only(f"95 % response, {k}", "s", m[k]["response95_s"]),
                    figure_only(f"angle RMS, {k}", "deg", m[k]["angle_rms_deg"]),
                    figure_only(f"largest angle 6 s after the start (residual sway), {k}", "deg",
                                m[k]["residual_sway_deg"])]
    discussion = [
        "The shaper (horizontal.reference_shaper) convolves the low-passed target with impulses "
        "half a pendulum period apart (ZV: 1/2, 1/2; ZVD: 1/4, 1/2, 1/4 over a full period), the "
        "period from the measured cable length every cycle. With the paper's law kept on top it "
        "cuts the sway of the move (angle RMS) at the cost of the shaper's delay in move time; "
        "without angle feedback it leaves more residual sway, since nothing damps what the cart's "
        "own lag and the operator put in.",
        "Default shipped: no shaper. The paper's law already keeps the angle RMS well under the "
        "paper's figure, moves faster, and damps sway from any cause (an operator's push, a "
        "wrong length); the ZV shaper on top of it is the option for sway-sensitive loads "
        "(horizontal.reference_shaper = \"zv\").",
    ]
    return Result("S", "Beyond the paper: input-shaped autonomous moves", "as E4, zeta 0.9", metrics,
                  discussion, extra=m), traces


# --- E5 ---------------------------------------------------------------------------------

E5_PHASES = ((0.2, 3.5, 2.2), (-0.6, 7.0, 2.0), (0.6, 10.5, 1.9), (-0.2, 13.5, 2.5))  # (speed up, start, length)


def e5_run(short: bool = False, cfg_over: dict | None = None, seed: int = 16) -> Trace:
    phases = E5_PHASES[:3] if short else E5_PHASES
    ops = [person("z", v, start, dur, max_force_N=120.0, arm=True) for v, start, dur in phases]
    end = phases[-1][1] + phases[-1][2] + 1.0
    scn = scenario("float", 1.25, end, seed, operator=ops,
                   pendant_events=[{"at_s": COOPERATION_AT_S, "mode": "cooperation"},
                                   {"at_s": 2.5, "float_on": "on"}])
    return run(scn, config(cfg_over))


def e5(short: bool = False, trace: Trace | None = None):
    tr = trace or e5_run(short)
    t = tr.t
    forces = {}
    for v, start, dur in (E5_PHASES[:3] if short else E5_PHASES):
        mask = steady_mask(t, tr.truth["vpz_mps"], v, start, start + dur, tolerance=0.1, min_s=0.3)
        forces[v] = float(np.mean(np.abs(tr.truth["f_h_N"][mask]))) if mask.any() else math.nan
    touching = np.abs(tr.truth["f_h_N"]) > 0.5
    active = t >= 3.0
    err = tr.signals["operator_force_N"] - tr.truth["f_h_N"]
    metrics = []
    for v, paper in ((0.2, 15.0), (0.6, 50.0)):
        for direction, sign in (("up", 1), ("down", -1)):
            if sign * v in forces:
                metrics.append(at_most(f"operator force at {v} m/s {direction}", "N", forces[sign * v], paper))
    metrics.append(figure_only("operator-force estimate error RMS (float on)", "N", rms(err[active])))
    metrics.append(figure_only("operator-force estimate error RMS while he pushes", "N",
                               rms(err[active & touching])))
    discussion = [
        "Float mode, 45 kg, the mass estimated while nobody touches; a person lifts and lowers the "
        "payload through a compliant arm, to get and hold 0.2 and 0.6 m/s. The force is the simulator's "
        "true operator force along the cable, averaged while the payload holds the speed within 10 %.",
    ]
    return Result("E5", "Float mode: operator force for steady vertical motion", "45 kg, L_p = 1.25 m",
                  metrics, discussion, extra={"forces": {str(k): v for k, v in forces.items()}}), {"float": tr}


# --- E6 ---------------------------------------------------------------------------------

ZONES = {"I": (3.0, 11.0), "II": (12.0, 22.0), "III": (23.0, 31.0)}
METHODS = ("accelerometer", "individual", "fusion")


def e6_winch(t: float) -> float | None:
    """Zone I slow, zone III fast vertical moves: the winch speed wanted (m/s, + pays out)."""
    lo, hi = ZONES["I"]
    if lo <= t < hi:
        return 0.12 * math.sin(2 * math.pi * 0.25 * (t - lo))
    lo, hi = ZONES["III"]
    if lo <= t < hi:
        # five whole periods in the zone: the move ends where it began
        return 0.45 * math.sin(2 * math.pi * 0.625 * (t - lo))
    return None


def e6_length_targets(length0_m: float, every_s: float = 0.05) -> list[dict]:
    """The pendant's target cable length for the zone I and III moves, sent as the
    pendant sends it (20 Hz): the length e6_winch's speeds give, so the firmware's own
    vertical move (limits, reference filter) drives the winch as a site would, and the
    estimators see only the acceleration the drive really makes."""
    events = []
    for zone in ("I", "III"):
        lo, hi = ZONES[zone]
        length, t = length0_m, lo
        while t < hi:
            events.append({"at_s": round(t, 4), "target_length_m": round(length, 4)})
            # (the speed over the next interval, integrated exactly enough at 1 ms)
            for k in range(round(every_s / 0.001)):
                length += e6_winch(t + k * 0.001) * 0.001
            t += every_s
        events.append({"at_s": round(hi, 4), "target_length_m": round(length0_m, 4)})
    return events


#: an ADXL330 whose 0 g offset never moves: no random walk, no temperature drift, no
#: warm-up (the datasheet's noise densities, gains and cross-axis kept)
DRIFT_FREE_ACCELEROMETER = {"bias_walk_mps2_per_rts": 0.0, "tempco_xy_mps2_per_K": 0.0,
                            "tempco_z_mps2_per_K": 0.0, "warmup_K": 0.0}


def e6_run(short: bool = False, seed: int = 17, accelerometer: dict | None = None) -> Trace:
    zones = ZONES
    horizontal = []
    lo, hi = zones["II"]
    targets = (1.25, 2.05, 1.25, 2.05, 1.65)
    for k, x in enumerate(targets):
        horizontal.append({"at_s": lo + 0.2 + k * (hi - lo - 1.0) / len(targets), "target_x_m": x})
    payload_length = 1.25
    vertical = e6_length_targets(payload_length - CM_OFFSET_M)
    events = sorted([{"at_s": COOPERATION_AT_S, "mode": "autonomous"}, *horizontal, *vertical],
                    key=lambda e: e["at_s"])
    sections = {"accelerometer": accelerometer} if accelerometer else {}
    scn = scenario("mass", payload_length, zones["III"][1] + 0.5, seed, pendant_events=events, **sections)
    return run(scn, config({"horizontal": {"autonomous_angle_feedback": False}}))


def mass_per_method(tr: Trace, forgetting: float = 0.998) -> dict[str, np.ndarray]:
    """The firmware's recursive mass estimator run with each method's acceleration."""
    out = {}
    tension = tr.signals["tension_N"]
    for method in METHODS:
        acc = tr.signals[f"a_{method}_mps2"]
        est = MassEstimator(forgetting, 1e4)
        series = np.empty_like(tension)
        for k, (f, a) in enumerate(zip(tension, acc)):
            if math.isfinite(f) and math.isfinite(a) and a < -1.0 and f > 20.0:
                est.update(f, a)
            series[k] = est.mass_kg
        out[method] = series
    return out


def zone_errors(tr: Trace, est: dict[str, np.ndarray], mass: float) -> dict[str, dict[str, float]]:
    """Each zone's relative RMS mass error per method (from half a second into the zone)."""
    out = {}
    for z, (lo, hi) in ZONES.items():
        sel = (tr.t >= lo + 0.5) & (tr.t < hi)
        out[z] = {m: rms((series[sel] - mass) / mass) for m, series in est.items()}
    return out


def e6(short: bool = False, float_trace: Trace | None = None):
    tr = e6_run(short)
    mass = tr.truth["mass_kg"][0]
    est = mass_per_method(tr)
    t = tr.t
    zone_err = zone_errors(tr, est, mass)
    allsel = np.zeros_like(t, dtype=bool)
    for lo, hi in ZONES.values():
        allsel |= (t >= lo + 0.5) & (t < hi)
    overall = {m: rms((est[m][allsel] - mass) / mass) for m in METHODS}
    metrics = []
    for m in METHODS:
        paper = {"fusion": 0.0556, "individual": 0.0585, "accelerometer": 0.1116}[m]
        metrics.append(figure_only(f"mass error RMS, {m}, all zones", "fraction", overall[m], paper))
        for z in ZONES:
            metrics.append(figure_only(f"mass error RMS, {m}, zone {z}", "fraction", zone_err[z][m]))
    fusion_best = overall["fusion"] <= min(overall["individual"], overall["accelerometer"])
    metrics.append(Metric("fusion best overall", "", fusion_best, "yes", "qualitative", fusion_best))
    ind_ii = zone_err["II"]["individual"] < zone_err["II"]["accelerometer"]
    metrics.append(Metric("individual better than accelerometer in zone II", "", ind_ii, "yes",
                          "qualitative", ind_ii))
    acc_i_iii = (zone_err["I"]["accelerometer"] < zone_err["I"]["individual"]
                 and zone_err["III"]["accelerometer"] < zone_err["III"]["individual"])
    metrics.append(Metric("accelerometer better than individual in zones I and III", "", acc_i_iii, "yes",
                          "qualitative", acc_i_iii))
    # zone I again with an accelerometer that does not drift at all: what its datasheet
    # noise alone costs through the same estimator (why zone I cannot be the paper's here)
    ideal_zone_i = {}
    if not short:
        ideal = e6_run(short, accelerometer=DRIFT_FREE_ACCELEROMETER)
        ideal_zones = zone_errors(ideal, mass_per_method(ideal), mass)
        ideal_zone_i = {m: ideal_zones["I"][m] for m in ("accelerometer", "individual")}
        for m, err in ideal_zone_i.items():
            metrics.append(figure_only(f"mass error RMS, {m}, zone I, an accelerometer that never drifts",
                                       "fraction", err, note="datasheet noise, gains and cross-axis only"))
    # operator force, first in this run (nobody touches: every newton estimated is an
    # error), with the mass the firmware had estimated before the moves began
    # The force judged is the one the float admittance acts on: f_H = -m a - T with the
    # tension the firmware's force uses, through the admittance's own force filter (the
    # true force through the same filter); the raw per-period errors are figures.
    band, order = FwConfig().float.force_filter_hz, FwConfig().float.force_filter_order
    m0 = float(tr.signals["mass_kg"][np.searchsorted(t, ZONES["I"][0]) - 1])
    ft = float_trace or e5_run(short)
    fm = ft.signals["mass_kg"]
    active = ft.t >= 3.0
    f_err, f_err_float, f_raw, f_raw_float = {}, {}, {}, {}
    for m in METHODS:
        f_hat = -m0 * tr.signals[f"a_{m}_mps2"] - tr.signals["tension_force_N"]
        f_raw[m] = rms(f_hat[allsel] - tr.truth["f_h_N"][allsel])
        f_err[m] = rms((lowpass(f_hat, band, order) - lowpass(tr.truth["f_h_N"], band, order))[allsel])
        # then in the E5 float run, where the operator lifts and lowers
        f_hat = -fm * ft.signals[f"a_{m}_mps2"] - ft.signals["tension_force_N"]
        f_raw_float[m] = rms((f_hat - ft.truth["f_h_N"])[active])
        f_err_float[m] = rms((lowpass(np.nan_to_num(f_hat), band, order) - lowpass(ft.truth["f_h_N"], band, order))[active])
    reduction = 1.0 - f_err["fusion"] / f_err["accelerometer"]
    reduction_float = 1.0 - f_err_float["fusion"] / f_err_float["accelerometer"]
    for m in METHODS:
        metrics.append(figure_only(f"operator-force error RMS, {m}, zones I-III, per period", "N", f_raw[m]))
    for m in METHODS:
        metrics.append(figure_only(f"operator-force error RMS, {m}, zones I-III, as the admittance sees it "
                                   f"({band:g} Hz)", "N", f_err[m]))
    metrics.append(Metric("operator-force error, fusion against accelerometer, zones I-III", "reduction",
                          reduction, 0.50, ">=", bool(reduction >= 0.50)))
    for m in METHODS:
        metrics.append(figure_only(f"operator-force error RMS, {m}, E5 float run, as the admittance sees it",
                                   "N", f_err_float[m]))
    metrics.append(figure_only("operator-force error, fusion against accelerometer, E5 float run",
                               "reduction", reduction_float, 0.40))
    discussion = [
        "The winch makes a slow (zone I, 0.12 m/s, 0.25 Hz) and a fast (zone III, 0.45 m/s, "
        "0.625 Hz) vertical move, the firmware's own autonomous moves to the pendant's target "
        "length sent at 20 Hz (the acceleration the estimators see is the drive's, not a "
        "scripted one), and the bridge through steps of 0.8 m without angle "
        "feedback (zone II, sway up to several degrees), nobody touching. Each method's "
        "acceleration goes through the firmware's recursive mass estimator (forgetting 0.998); "
        "the error is relative to the true 45 kg (the paper does not say its unit).",
        "Zone I (accelerometer better than individual) is not met, and cannot be on this plant "
        "with the paper's estimator: the drum's term of the individual method is good to about "
        "0.6 mm/s^2 on average in the slow moves (a servo winch with a 4096-count encoder "
        "following a smooth trajectory the firmware knows), which is 60 ug. The ADXL330's noise "
        "density alone (350 ug/sqrt(Hz) on its Z axis) through the estimator's memory "
        "(forgetting 0.998 at 500 Hz: a noise bandwidth of (1 - 0.998) / (1 + 0.998) x 250 Hz, "
        "0.25 Hz) is 175 ug, and its datasheet's 0 g offset drift (about 1 mg/degC) exceeds the "
        "drum's error at 0.06 degC of warming. The run repeated with an accelerometer that never "
        "drifts (the figures above) shows it: its zone I error is still above the individual "
        "method's. The paper's crane had a DC winch on a pulley; making the drum's term worse than "
        "a servo's to reproduce its ordering would be tuning the plant to the result.",
        "Operator-force errors: f_H = -m a - f_L with each method's acceleration against the "
        "simulator's true force, in this run (nobody touches, so every newton is an error; mass "
        "as estimated before the moves) and in the E5 float run (he lifts and lowers, no sway). "
        "Judged as the float admittance sees the force: both through its first-order force "
        "filter ([float] force_filter_hz and _order), f_L the tension the firmware's force uses (delayed as "
        "the accelerometer's output filter delays its reading); the per-period errors, dominated "
        "by the accelerometer's white noise that the filter removes, are given as figures.",
    ]
    return Result("E6", "Mass estimation: accelerometer, individual and fusion methods",
                  "45 kg, L_p = 1.25 m, L_a = 0.9 m", metrics, discussion,
                  extra={"zones": zone_err, "overall": overall, "force_error_N": f_err,
                         "zone_i_drift_free": ideal_zone_i,
                         "force_error_float_N": f_err_float}), \
        {"mass": tr, "estimates": est}


# --- E7 ---------------------------------------------------------------------------------

def e7_signal(dt: float = PERIOD_S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """As the paper's Fig. 3: a cable pushed to 3 deg and released, with small fast
    oscillations (0.3 deg at 9 Hz) on top. Returns t, slow part, whole signal."""
    t = np.arange(0.0, 6.0, dt)
    slow = np.zeros_like(t)
    rise = (t >= 1.0) & (t < 2.0)
    slow[rise] = 3.0 * (t[rise] - 1.0)
    slow[(t >= 2.0) & (t < 3.5)] = 3.0
    fall = (t >= 3.5) & (t < 3.8)
    slow[fall] = 3.0 * (1 - (t[fall] - 3.5) / 0.3)
    fast = 0.3 * np.sin(2 * math.pi * 9.0 * t)
    return t, slow, slow + fast


def _ripple(y: np.ndarray, sel: np.ndarray) -> float:
    return float(np.max(y[sel]) - np.min(y[sel])) / 2


def _crossing_delay(t: np.ndarray, y: np.ndarray, slow: np.ndarray, level: float, rising: bool) -> float:
    """How much later the output crosses ``level`` than the slow signal does."""
    def first(sig, after):
        ok = (sig >= level) if rising else (sig <= level)
        idx = np.nonzero(ok & (t >= after))[0]
        return float(t[idx[0]]) if len(idx) else math.inf
    start = 1.0 if rising else 3.5
    return first(y, start) - first(slow, start)


def _filters_compared(rise_degps: float, fall_degps: float) -> dict:
    t, slow, x = e7_signal()
    lim = MagnitudeRateLimiter(rise_degps, fall_degps)
    y_rl = np.array([lim.step(v, PERIOD_S) for v in x])
    hold = (t >= 2.5) & (t < 3.5)     # the cable held at 3 deg: what is left of the 0.3 deg at 9 Hz
    ripple_rl = _ripple(y_rl, hold)

    def lowpass(fc: float) -> np.ndarray:
        a = 1.0 - math.exp(-2 * math.pi * fc * PERIOD_S)
        y, out = 0.0, np.empty_like(x)
        for k, v in enumerate(x):
            y += a * (v - y)
            out[k] = y
        return out

    # the low-pass corner that leaves the same ripple (bisection on a log scale)
    lo, hi = 0.05, 50.0
    for _ in range(30):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if _ripple(lowpass(mid), hold) < ripple_rl else (lo, mid)
    fc = math.sqrt(lo * hi)
    y_lp = lowpass(fc)
    return {"rise_degps": rise_degps, "lowpass_corner_hz": fc, "ripple_in_deg": 0.3, "ripple_out_deg": ripple_rl,
            "release_lag_rate_limiter_s": _crossing_delay(t, y_rl, slow, 1.5, rising=False),
            "release_lag_lowpass_s": _crossing_delay(t, y_lp, slow, 1.5, rising=False),
            "rise_lag_rate_limiter_s": _crossing_delay(t, y_rl, slow, 1.5, rising=True),
            "rise_lag_lowpass_s": _crossing_delay(t, y_lp, slow, 1.5, rising=True),
            "series": {"t": t, "x": x, "slow": slow, "rate_limiter": y_rl, "lowpass": y_lp}}


def e7(short: bool = False):
    p = config().angle_processing
    cases = {"product": _filters_compared(p.rate_rise_degps, p.rate_fall_degps),
             "slow rise": _filters_compared(2.0, p.rate_fall_degps)}
    metrics = []
    for name, c in cases.items():
        tag = f"{name}, rise {c['rise_degps']:g} deg/s"
        metrics += [
            figure_only(f"9 Hz ripple left while held (both filters), {tag}", "deg", c["ripple_out_deg"],
                        note="0.3 deg in"),
            figure_only(f"low-pass corner of equal attenuation, {tag}", "Hz", c["lowpass_corner_hz"]),
            figure_only(f"lag back to vertical, rate limiter, {tag}", "s", c["release_lag_rate_limiter_s"]),
            figure_only(f"lag back to vertical, low-pass, {tag}", "s", c["release_lag_lowpass_s"]),
            figure_only(f"lag on the way out, rate limiter, {tag}", "s", c["rise_lag_rate_limiter_s"]),
            figure_only(f"lag on the way out, low-pass, {tag}", "s", c["rise_lag_lowpass_s"])]
    c = cases["slow rise"]
    less_lag = (c["ripple_out_deg"] < 0.5 * c["ripple_in_deg"]
                and c["release_lag_rate_limiter_s"] < 0.5 * c["release_lag_lowpass_s"])
    metrics.append(Metric("rate limiter: far less lag at equal attenuation", "", less_lag,
                          "removes them with far less lag", "qualitative", less_lag,
                          "with a rise limit that halves the ripple: lag back to vertical less than "
                          "half the low-pass's"))
    discussion = [
        "The firmware's magnitude rate limiter (no deadband, as in the paper's Fig. 3) against a "
        "first-order low-pass whose corner is chosen so that both leave the same 9 Hz ripple while "
        "the cable is held at 3 deg. Synthetic input (the filters are pure functions of the angle): "
        "a push to 3 deg in 1 s, held, released in 0.3 s, 0.3 deg at 9 Hz throughout. Lags are "
        "where the output crosses half height, against the input without the ripple.",
        "A rate limiter only flattens oscillations faster than its rise limit (0.3 deg at 9 Hz "
        "rises at up to 17 deg/s): the product's 8 deg/s, chosen for the 0.05 deg vibration of the "
        "simulated cable, takes little off this ripple, and an equal low-pass is so fast it costs "
        "no lag either. With a 2 deg/s rise the ripple is mostly gone; the rate limiter still goes "
        "back to vertical at once, the low-pass of equal attenuation lags. On the way out the rate "
        "limiter lags as much as the low-pass or more: it trades rise for fall, which is the right "
        "trade for a crane (never push the cart after the operator has let go).",
    ]
    series = {k: v.pop("series") for k, v in cases.items()}
    return Result("E7", "Angle filter: rate limiter against a low-pass", "0.3 deg at 9 Hz on a 3 deg push",
                  metrics, discussion, extra=cases), series


# --- Kalman process models ---------------------------------------------------------------

def kalman_models(short: bool = False, e1_traces=None):
    rows = {}
    traces = {}
    for model in ("pendulum", "kinematic3"):
        over = merge(PAPER, {"kalman": {"model": model}})  # (on the paper's law: E1 and E3 as the paper ran them)
        tr = impulse_run(1.2, over, 8.0 if short else 10.0)
        truth_th = tr.truth["theta1_rad"]
        truth_rate = np.gradient(truth_th, tr.t)
        sel = tr.t >= 1.0
        meas = impulse_measures(tr)
        _, f02 = steady_push(0.2, over, short)
        rows[model] = {"angle_err_rms_deg": rms((tr.signals["theta1_rad"] - truth_th)[sel]) / DEG,
                       "rate_err_rms_degps": rms((tr.signals["theta1_dot_radps"] - truth_rate)[sel]) / DEG,
                       "e1_settle_1p2_s": meas["settle_s"], "e3_force_0p2_N": f02}
        traces[model] = tr
    metrics = []
    for model, r in rows.items():
        metrics += [figure_only(f"angle error RMS, {model}", "deg", r["angle_err_rms_deg"]),
                    figure_only(f"angular rate error RMS, {model}", "deg/s", r["rate_err_rms_degps"]),
                    figure_only(f"E1 settle at 1.2 m, {model}", "s", r["e1_settle_1p2_s"]),
                    figure_only(f"E3 force at 0.2 m/s, {model}", "N", r["e3_force_0p2_N"])]
    discussion = [
        "Errors against the simulator's true angle (the angle error is mostly the Hall sensor's "
        "datasheet offset, 0.23 deg, which homing passes to the encoder) and the true angular rate "
        "(its numerical derivative). The pendulum model, driven by the measured cart acceleration, "
        "knows why the cable moves and gives the better rate; the kinematic model has to infer it "
        "from the angle. Both give the same E1 and E3 within a few per cent: the controller's "
        "quality is limited by the law, not by the filter. Shipped default: pendulum.",
    ]
    return Result("K", "Beyond the paper: the two Kalman process models", "E1 at 1.2 m and E3 at 0.2 m/s",
                  metrics, discussion, extra=rows), traces
