"""The sensor nodes: what each would put on the bus given the true state.

Quantisation happens where the hardware does it: the encoders count whole
counts here; ADC codes come from the DBC's scaling when the frame is packed.
The rails too: every value saturates at its DBC signal's range when the
simulator packs the frame (``Simulator.saturated``), so a Hall at its end stop,
a length beyond the Hall's range or a drifting sensor reads its rail.
"""
from __future__ import annotations

import math
import random

from drivers.frames import Accelerometer, CableAngle, LoadCell, WinchSensor
from firmware.units import DEG, G

from .plant import Plant
from .scenario import Scenario

COUNT_RAD = 2 * math.pi / 4000     # cable angle encoders, 4000 counts/rev
WINCH_COUNT_M = 0.2 / 4000         # drum encoder: 0.2 m circumference, 4000 counts/rev
LOAD_CELL_RATING_N = 889.6         # 200 lbf
UG = G * 1e-6  # one micro-g, m/s^2


class Sensors:
    def __init__(self, scenario: Scenario, plant: Plant, dt_s: float, rng: random.Random):
        self.sc = scenario
        self.plant = plant
        self.dt_s = dt_s
        self.rng = rng
        a = scenario.accelerometer
        self.bias = a.bias_mps2
        self.bias_step = a.bias_walk_mps2_per_rts * math.sqrt(dt_s)
        self.sigma_xy = a.noise_xy_ug_per_rthz * UG * math.sqrt(a.bandwidth_hz)
        self.sigma_z = a.noise_z_ug_per_rthz * UG * math.sqrt(a.bandwidth_hz)
        if a.draw_part:
            # a part drawn from the seed: gains within the datasheet's +-10 %, cross-axis within +-2 %
            # (its own generator, so the noise that follows is the same as with the sample)
            part = random.Random(scenario.run.seed * 7919 + 17)
            gains = [part.uniform(0.9, 1.1) for _ in range(3)]
            cross = [part.uniform(-0.02, 0.02) for _ in range(6)]
        else:
            gains = [a.gain_x, a.gain_y, a.gain_z]
            cross = [a.cross_xy, a.cross_xz, a.cross_yx, a.cross_yz, a.cross_zx, a.cross_zy]
        cxy, cxz, cyx, cyz, czx, czy = cross
        gx, gy, gz = gains
        #: output = M (specific force): each axis's gain times (its own + the others' shares)
        self.accel_matrix = ((gx, gx * cxy, gx * cxz), (gy * cyx, gy, gy * cyz), (gz * czx, gz * czy, gz))
        self.accel_alpha = 1.0 - math.exp(-2 * math.pi * a.filter_hz * dt_s)
        self._accel_out: list[float] | None = None
        self.temperature_rise_K = 0.0
        lc = scenario.load_cell
        self.load_alpha = 1.0 if lc.filter_hz <= 0 else 1.0 - math.exp(-2 * math.pi * lc.filter_hz * dt_s)
        self._load_out: float | None = None
        th1, th2 = plant.angles()
        self._enc0 = (th1, th2)
        self._winch0 = plant.s.length_m
        self.vibration_rad = 0.0
        phase = scenario.angle_sensor.vibration_phase_deg
        self._vibration_phase = (random.Random(scenario.run.seed * 104729 + 3).uniform(0.0, 2 * math.pi)
                                 if phase < 0.0 else math.radians(phase))

    # -- one frame per node ----------------------------------------------------------------
    def cable_angle(self, t_s: float, hall_drift_rad: float = 0.0) -> CableAngle:
        s = self.sc.angle_sensor
        rng = self.rng
        th1, th2 = self.plant.angles()
        vib = s.vibration_deg * DEG * math.sin(2 * math.pi * s.vibration_hz * t_s + self._vibration_phase)
        self.vibration_rad = vib
        th1 += vib
        th2 += 0.7 * vib
        enc1 = round((th1 - self._enc0[0]) / COUNT_RAD) + s.encoder_zero1_counts
        enc2 = round((th2 - self._enc0[1]) / COUNT_RAD) + s.encoder_zero2_counts
        noise = s.hall_noise_deg * DEG
        k = s.hall_cubic_per_rad2
        hall1 = s.hall_offset1_rad + s.hall_gain1 * th1 * (1 + k * th1 * th1) + rng.gauss(0, noise)
        hall2 = s.hall_offset2_rad + s.hall_gain2 * th2 * (1 + k * th2 * th2) + rng.gauss(0, noise)
        return CableAngle(enc1 * COUNT_RAD, enc2 * COUNT_RAD, hall1 + hall_drift_rad, hall2)

    def winch(self, hall_drift_m: float = 0.0) -> WinchSensor:
        s = self.sc.winch_sensor
        cable = self.plant.s.length_m - self.sc.payload.cm_offset_m  # L_c, pivot to attachment
        enc = round((self.plant.s.length_m - self._winch0) / WINCH_COUNT_M) * WINCH_COUNT_M
        hall = cable + s.hall_offset_m + self.rng.gauss(0, s.hall_noise_m) + hall_drift_m
        return WinchSensor(enc, hall)

    def load_cell(self, drift_N: float = 0.0) -> LoadCell:
        true = self.plant.acc.tension_N
        if self._load_out is None:
            self._load_out = true
        self._load_out += self.load_alpha * (true - self._load_out)  # the amplifier's low-pass
        t = self._load_out + self.rng.gauss(0, self.sc.load_cell.noise_N) + drift_N
        return LoadCell(t, int(t > LOAD_CELL_RATING_N))

    def accel_distance_m(self) -> float:
        """Pivot to accelerometer now: clamped on the cable, it rides with it as the winch
        reels (L_a at the start)."""
        return self.sc.accelerometer.distance_m + (self.plant.s.length_m - self._winch0)

    def _elastic_specific_force(self) -> tuple[float, float, float]:
        """Specific force at the sensor on an elastic rope, world frame.

        The rope is massless and its strain even along it, so the sensor, clamped at d from
        the pivot (unstretched), sits at D = d + beta (r - l) along e: beta is the share of the
        stretch r - l that is the rope's (the load cell deflects at the hook, below the sensor)
        times d over the rope's length (``Plant.sensor_stretch_fraction``). beta is taken
        constant over the instant (its own rate, from reeling, multiplies a sub-millimetre
        stretch). With r = rho e: q = c + D e, q_dd = c_dd + D_dd e + 2 D_dot e_dot + D e_dd,
        e_dot and e_dd from the actual pivot-to-payload vector (not from l)."""
        p, acc = self.plant, self.plant.acc
        s = p.s
        rx, ry, rz = s.px - s.cx, s.py - s.cy, s.pz
        rho = math.sqrt(rx * rx + ry * ry + rz * rz)
        ex, ey, ez = rx / rho, ry / rho, rz / rho
        wx, wy, wz = s.vpx - s.vcx, s.vpy - s.vcy, s.vpz
        rho_d = wx * ex + wy * ey + wz * ez
        edx, edy, edz = (wx - rho_d * ex) / rho, (wy - rho_d * ey) / rho, (wz - rho_d * ez) / rho
        rddx, rddy, rddz = acc.apx - acc.acx, acc.apy - acc.acy, acc.apz
        rho_dd = rddx * ex + rddy * ey + rddz * ez + rho * (edx * edx + edy * edy + edz * edz)
        eddx = (rddx - rho_dd * ex - 2 * rho_d * edx) / rho
        eddy = (rddy - rho_dd * ey - 2 * rho_d * edy) / rho
        eddz = (rddz - rho_dd * ez - 2 * rho_d * edz) / rho
        ld, ldd = s.length_rate_mps, p.length_accel
        d = self.accel_distance_m()
        beta = p.sensor_stretch_fraction(d)
        dd = d + beta * (rho - s.length_m)
        dd_d = ld + beta * (rho_d - ld)
        dd_dd = ldd + beta * (rho_dd - ldd)
        qx = acc.acx + dd_dd * ex + 2 * dd_d * edx + dd * eddx
        qy = acc.acy + dd_dd * ey + 2 * dd_d * edy + dd * eddy
        qz = dd_dd * ez + 2 * dd_d * edz + dd * eddz
        return qx, qy, qz + G

    def accelerometer(self, drift_mps2: float = 0.0, t_s: float | None = None) -> Accelerometer:
        """Specific force at L_a along the cable, in the sensor's frame (z along e)."""
        p = self.plant
        if p.elastic:
            ex, ey, ez = p.unit_vector()
            fx, fy, fz = self._elastic_specific_force()
        else:
            ex, ey, ez, fx, fy, fz = self._rigid_specific_force()
        return self._accelerometer_frame(ex, ey, ez, fx, fy, fz, drift_mps2, t_s)

    def _rigid_specific_force(self) -> tuple[float, float, float, float, float, float]:
        """Specific force at the sensor on the rigid cable (|p - c| = l), world frame."""
        p, acc = self.plant, self.plant.acc
        s = p.s
        ex, ey, ez = p.unit_vector()
        l = s.length_m
        # e_dot and e_dd from r = l e: r_dot = l_dot e + l e_dot, r_dd = l_dd e + 2 l_dot e_dot + l e_dd
        wx, wy, wz = s.vpx - s.vcx, s.vpy - s.vcy, s.vpz
        edx, edy, edz = ((wx - s.length_rate_mps * ex) / l, (wy - s.length_rate_mps * ey) / l,
                         (wz - s.length_rate_mps * ez) / l)
        rddx, rddy, rddz = acc.apx - acc.acx, acc.apy - acc.acy, acc.apz
        ldd = p.length_accel
        eddx = (rddx - ldd * ex - 2 * s.length_rate_mps * edx) / l
        eddy = (rddy - ldd * ey - 2 * s.length_rate_mps * edy) / l
        eddz = (rddz - ldd * ez - 2 * s.length_rate_mps * edz) / l
        # the sensor is clamped on the cable, in line with it, so it rides with the
        # cable when the winch reels: it is la from the pivot at the start and
        # d = la + (l - l0) now; q = c + d e, q_dd = c_dd + l_dd e + 2 l_dot e_dot + d e_dd
        d = self.accel_distance_m()
        ld = s.length_rate_mps
        qx = acc.acx + ldd * ex + 2 * ld * edx + d * eddx
        qy = acc.acy + ldd * ey + 2 * ld * edy + d * eddy
        qz = ldd * ez + 2 * ld * edz + d * eddz
        fx, fy, fz = qx, qy, qz + G  # specific force = acceleration - gravity
        return ex, ey, ez, fx, fy, fz

    def _accelerometer_frame(self, ex, ey, ez, fx, fy, fz, drift_mps2, t_s) -> Accelerometer:
        """The sensor's frame, its element and its output filter on a specific force."""
        axial = fx * ex + fy * ey + fz * ez
        # transverse axes: x in the cable's XZ plane, y completing the frame
        ux, uz = -ez, ex
        n = math.hypot(ux, uz) or 1.0
        ux, uz = ux / n, uz / n
        tx = fx * ux + fz * uz
        vx, vy, vz = ey * uz, ez * ux - ex * uz, -ey * ux  # e x u
        ty = fx * vx + fy * vy + fz * vz
        self.bias += self.rng.gauss(0, self.bias_step)
        rng = self.rng
        a = self.sc.accelerometer
        if t_s is not None:  # warming up after power-up: the 0 g offsets drift with it
            self.temperature_rise_K = a.warmup_K * (1.0 - math.exp(-t_s / a.warmup_time_s))
        dT = self.temperature_rise_K
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = self.accel_matrix
        # the sensing element (gain, cross-axis, offsets, noise), then the output filter
        u = (m00 * tx + m01 * ty + m02 * axial + a.tempco_xy_mps2_per_K * dT + rng.gauss(0, self.sigma_xy),
             m10 * tx + m11 * ty + m12 * axial + a.tempco_xy_mps2_per_K * dT + rng.gauss(0, self.sigma_xy),
             m20 * tx + m21 * ty + m22 * axial + self.bias + a.tempco_z_mps2_per_K * dT + rng.gauss(0, self.sigma_z))
        y = self._accel_out
        if y is None:
            y = self._accel_out = list(u)
        k = self.accel_alpha
        for i in range(3):
            y[i] += k * (u[i] - y[i])
        return Accelerometer(y[0], y[1], y[2] + drift_mps2)
