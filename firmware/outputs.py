"""What one period sends and shows: the cycle's last phase.

The three drive commands (the CiA 402 control word of the mode and the limited
velocities), the FW_STATUS content, and the internal signals worth plotting.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.dbc import load_database
from drivers.frames import (
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    DriveCommand,
    DrivePdoCommand,
    FirmwareMode,
    FirmwareStatus,
)

from .control import Control
from .estimation import Estimates
from .inputs import CycleInputs
from .modes import PendantRequest, lift_inhibited
from .safety import drives_enabled

_STATUS = load_database().get_message_by_name("FW_STATUS")
#: what FW_STATUS can carry (the DBC's ranges)
MASS_MAX_KG = _STATUS.get_signal_by_name("mass_est_kg").maximum
LENGTH_MAX_M = _STATUS.get_signal_by_name("cable_length_m").maximum


@dataclass(slots=True)
class CycleOutputs:
    commands: tuple[DriveCommand, DriveCommand, DriveCommand]  # X, Y, Z
    status: FirmwareStatus
    #: what happened this cycle, for the log: mode transitions, faults raised or reset
    events: tuple[str, ...] = ()
    #: what the signals are made of, taken as the period ended (the state moves on)
    snapshot: tuple = ()
    _signals: dict | None = None
    #: the drives (axis letters) to configure again now: a drive that reset mid-run, on
    #: the operator's fault reset (the service's background worker does it, never the loop)
    reconfigure: tuple[str, ...] = ()

    @property
    def signals(self) -> dict[str, float]:
        """The internal signals worth plotting, built when first asked for (most
        periods of the live loop nobody asks)."""
        if self._signals is None:
            self._signals = _signals(*self.snapshot)
        return self._signals


def drive_pdo(cmd: DriveCommand, counts_per_m: float) -> DrivePdoCommand:
    """A command as its drive's RPDO1: the target velocity in the drive's counts per second."""
    return DrivePdoCommand(cmd.control_word, round(cmd.target_velocity_mps * counts_per_m))


def drive_pdos(commands, drives) -> tuple[DrivePdoCommand, DrivePdoCommand, DrivePdoCommand]:
    """The three commands (X, Y, Z) as RPDO1s, scaled by ``[drives]`` (a DrivesConfig)."""
    return tuple(drive_pdo(c, drives.counts_per_m(a)) for c, a in zip(commands, "XYZ"))


def command_of_pdo(pdo: DrivePdoCommand, counts_per_m: float) -> DriveCommand:
    """An RPDO1 in SI (what a drive, the simulator or a replay reads from it)."""
    return DriveCommand(pdo.control_word, pdo.target_velocity / counts_per_m)


def control_word(mode: FirmwareMode, shutdown: bool, reset: bool) -> int:
    """The drives' CiA 402 control word for the mode: enabled while the crane moves
    (a stop ramp included), switched on in idle, shut down otherwise."""
    if drives_enabled(mode):
        return int(CW_ENABLE_OPERATION)
    if mode == FirmwareMode.IDLE and not shutdown:
        return int(CW_SWITCH_ON)
    return int(CW_FAULT_RESET if reset else CW_SHUTDOWN)


def status(s, est: Estimates, req: PendantRequest) -> FirmwareStatus:
    mass = est.mass_kg
    return FirmwareStatus(
        mode=int(s.mode), float_active=int(s.float_active), unloaded=int(est.mass_valid and not est.loaded),
        lift_inhibited=int(lift_inhibited(s, est)), deadman_active=int(req.deadman), fault_bits=int(s.faults),
        mass_est_kg=min(max(mass, 0.0), MASS_MAX_KG) if math.isfinite(mass) else 0.0,
        cable_length_m=min(max(est.payload_length_m, 0.0), LENGTH_MAX_M))


def _snapshot(s, est: Estimates, ctl: Control) -> tuple:
    x, y, z = s.axes
    return (est, ctl, x.kalman.nis, y.kalman.nis, int(s.mode), int(s.faults), x.controller.reference_m,
            y.controller.reference_m, x.commanded, y.commanded, z.commanded)


def _signals(est: Estimates, ctl: Control, nis1: float, nis2: float, mode: int, faults: int, ref_x: float,
             ref_y: float, v_x: float, v_y: float, v_z: float) -> dict[str, float]:
    th, rate = est.theta_rad, est.theta_dot_radps
    a, gc, ga = est.payload_accel_by_method, ctl.cooperation, ctl.autonomous
    return {
        "theta1_rad": th[0], "theta2_rad": th[1], "theta1_dot_radps": rate[0], "theta2_dot_radps": rate[1],
        "theta1_ctl_rad": ctl.control_angle_rad[0], "theta2_ctl_rad": ctl.control_angle_rad[1],
        "beta1_rad": est.beta1_rad, "nis1": nis1, "nis2": nis2,
        "enc_hall1_rad": est.enc_hall_rad[0], "enc_hall2_rad": est.enc_hall_rad[1],
        "cable_length_m": est.cable_length_m, "payload_length_m": est.payload_length_m,
        "k_v": gc.k_v, "k_theta": gc.k_theta, "k_x_auto": ga.k_x, "k_theta_p_auto": ga.k_theta_p,
        "cart_ax_mps2": est.cart_accel_mps2[0], "cart_ay_mps2": est.cart_accel_mps2[1],
        "winch_acc_mps2": est.winch_accel_mps2, "a_accelerometer_mps2": a["accelerometer"],
        "a_individual_mps2": a["individual"], "a_fusion_mps2": a["fusion"],
        "a_payload_mps2": est.payload_accel_mps2, "tension_N": est.tension_N,
        "tension_force_N": est.force_tension_N, "accel_bias_mps2": est.accel_bias_mps2,
        "operator_force_N": est.operator_force_N, "mass_kg": est.mass_kg,
        "operator_force_x_N": est.operator_force_xy_N[0], "operator_force_y_N": est.operator_force_xy_N[1],
        "mode": float(mode), "faults": float(faults), "ref_x_m": ref_x, "ref_y_m": ref_y,
        "v_cmd_x_mps": v_x, "v_cmd_y_mps": v_y, "v_cmd_z_mps": v_z}


def outputs(s, inp: CycleInputs, est: Estimates, ctl: Control, req: PendantRequest,
            events: list[str]) -> CycleOutputs:
    """The outputs phase: commands as applied, status, signals, events."""
    # (bit 7 from the fault reset's train alone: the press itself, in the period a stop ends or
    # in a train's clear phase, gave a stray one-period pulse)
    word = control_word(s.mode, inp.shutdown, s.fault_reset_pulse)
    x, y, z = s.axes
    commands = (DriveCommand(word, x.commanded), DriveCommand(word, y.commanded), DriveCommand(word, z.commanded))
    return CycleOutputs(commands, status(s, est, req), tuple(events), _snapshot(s, est, ctl),
                        reconfigure=s.reconfigure)
