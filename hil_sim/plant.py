"""The gantry, winch, cable and payload: exact 3-D dynamics (SPEC section 4).

World frame X along the bridge, Y along the trolley, Z up. The cable pivot is
the cart c = (Xc, Yc, 0); the payload is a point mass at p, on a massless cable
of length l set by the winch. With e = (p - c)/|p - c|, gravity g = (0, 0, -g),
operator force F and tension T >= 0:

    m p_dd = -T e + m g + F
    M_x Xc_dd = F_x,drive + T e_x - b_x Xc_d      (likewise in Y)
    T = m (g cos(phi) - e.c_dd - l_dd + l |e_d|^2) + e.F

The carts' accelerations depend on T and T on them, so both are solved
together. T < 0 means the cable goes slack: the payload flies free until the
cable is taut again, when an inelastic impulse along the cable re-tensions it
(and kicks the carts). RK4 sub-steps; after each, the taut constraint
|p - c| = l and its rate are restored by projection.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from firmware.units import G


@dataclass
class PlantState:
    cx: float = 0.0
    cy: float = 0.0
    vcx: float = 0.0
    vcy: float = 0.0
    px: float = 0.0
    py: float = 0.0
    pz: float = 0.0
    vpx: float = 0.0
    vpy: float = 0.0
    vpz: float = 0.0
    length_m: float = 1.25   # pivot to payload centre of mass (L_p)
    length_rate_mps: float = 0.0
    taut: bool = True


@dataclass
class Accelerations:
    """Everything the sensors need from the last evaluation of the dynamics."""

    acx: float = 0.0
    acy: float = 0.0
    apx: float = 0.0
    apy: float = 0.0
    apz: float = -G
    tension_N: float = 0.0


class Plant:
    def __init__(self, mass_kg: float, cart_mass_x_kg: float, cart_mass_y_kg: float,
                 friction_x_Nspm: float, friction_y_Nspm: float, state: PlantState,
                 hold_carts: bool = False):
        self.m = mass_kg
        self.mx, self.my = cart_mass_x_kg, cart_mass_y_kg
        self.bx, self.by = friction_x_Nspm, friction_y_Nspm
        self.s = state
        self.hold_carts = hold_carts
        self.acc = Accelerations()
        self.length_accel = 0.0
        self.retension_impulses = 0
        self.last_impulse_Ns = 0.0

    @classmethod
    def hanging(cls, mass_kg: float, length_m: float, x_m: float, y_m: float, **kw) -> Plant:
        s = PlantState(cx=x_m, cy=y_m, px=x_m, py=y_m, pz=-length_m, length_m=length_m)
        return cls(mass_kg, state=s, **kw)

    # -- dynamics ---------------------------------------------------------------------
    def _derivs(self, cx, cy, vcx, vcy, px, py, pz, vpx, vpy, vpz, l, ld, ldd, fdx, fdy, fo, taut):
        """Accelerations (acx, acy, apx, apy, apz) and tension."""
        m = self.m
        rx, ry, rz = px - cx, py - cy, pz
        r = math.sqrt(rx * rx + ry * ry + rz * rz)
        ex, ey, ez = rx / r, ry / r, rz / r
        fox, foy, foz = fo
        hold = self.hold_carts
        if taut:
            # |e_dot|^2 from the relative velocity: r_dot = l_dot e + l e_dot
            wx, wy, wz = vpx - vcx, vpy - vcy, vpz
            rd = wx * ex + wy * ey + wz * ez
            edot_sq = max(0.0, (wx * wx + wy * wy + wz * wz) - rd * rd) / (l * l)
            cos_phi = -ez
            e_dot_f = ex * fox + ey * foy + ez * foz
            if hold:
                tension = m * (G * cos_phi - ldd + l * edot_sq) + e_dot_f
            else:
                free_x = (fdx - self.bx * vcx) / self.mx
                free_y = (fdy - self.by * vcy) / self.my
                num = m * (G * cos_phi - ex * free_x - ey * free_y - ldd + l * edot_sq) + e_dot_f
                den = 1.0 + m * ex * ex / self.mx + m * ey * ey / self.my
                tension = num / den
            if tension < 0.0:
                tension = 0.0  # the cable cannot push: slack from here on
        else:
            tension = 0.0
        if hold:
            acx = acy = 0.0
        else:
            acx = (fdx - self.bx * vcx + tension * ex) / self.mx
            acy = (fdy - self.by * vcy + tension * ey) / self.my
        apx = (-tension * ex + fox) / m
        apy = (-tension * ey + foy) / m
        apz = (-tension * ez + foz) / m - G
        return acx, acy, apx, apy, apz, tension

    def step(self, dt: float, drive_force_x: float, drive_force_y: float, length_accel: float,
             operator_force: tuple[float, float, float]) -> None:
        """Advance by dt with forces held over the step (RK4, then projection)."""
        s = self.s
        self.length_accel = length_accel
        y0 = (s.cx, s.cy, s.vcx, s.vcy, s.px, s.py, s.pz, s.vpx, s.vpy, s.vpz, s.length_m,
              s.length_rate_mps)
        taut = s.taut

        def f(y):
            cx, cy, vcx, vcy, px, py, pz, vpx, vpy, vpz, l, ld = y
            a = self._derivs(cx, cy, vcx, vcy, px, py, pz, vpx, vpy, vpz, l, ld, length_accel,
                             drive_force_x, drive_force_y, operator_force, taut)
            return (vcx, vcy, a[0], a[1], vpx, vpy, vpz, a[2], a[3], a[4], ld, length_accel), a

        k1, a1 = f(y0)
        k2, _ = f(tuple(y + 0.5 * dt * k for y, k in zip(y0, k1)))
        k3, _ = f(tuple(y + 0.5 * dt * k for y, k in zip(y0, k2)))
        k4, _ = f(tuple(y + dt * k for y, k in zip(y0, k3)))
        y = [y + dt / 6.0 * (p + 2 * q + 2 * r + w) for y, p, q, r, w in zip(y0, k1, k2, k3, k4)]
        (s.cx, s.cy, s.vcx, s.vcy, s.px, s.py, s.pz, s.vpx, s.vpy, s.vpz, s.length_m,
         s.length_rate_mps) = y
        self.acc = Accelerations(*a1)
        self._constrain(a1[5])

    def _constrain(self, tension: float) -> None:
        s = self.s
        rx, ry, rz = s.px - s.cx, s.py - s.cy, s.pz
        r = math.sqrt(rx * rx + ry * ry + rz * rz)
        ex, ey, ez = rx / r, ry / r, rz / r
        rd = (s.vpx - s.vcx) * ex + (s.vpy - s.vcy) * ey + s.vpz * ez  # radial rate
        if s.taut:
            if tension <= 0.0 and rd < s.length_rate_mps - 1e-9:
                s.taut = False  # payload moving in towards the pivot: slack
                return
        elif r < s.length_m or rd <= s.length_rate_mps:
            return  # still slack
        else:
            s.taut = True
            # inelastic re-tensioning: the radial relative speed jumps to the winch's,
            # the impulse shared between payload and carts by their masses
            dv = rd - s.length_rate_mps
            inv_m = 1.0 / self.m
            inv_c = 0.0 if self.hold_carts else (ex * ex / self.mx + ey * ey / self.my)
            j = dv / (inv_m + inv_c)
            s.vpx -= j * inv_m * ex
            s.vpy -= j * inv_m * ey
            s.vpz -= j * inv_m * ez
            if not self.hold_carts:
                s.vcx += j * ex / self.mx
                s.vcy += j * ey / self.my
            self.retension_impulses += 1
            self.last_impulse_Ns = j
            rd = s.length_rate_mps
        # projection onto |r| = l and d|r|/dt = l_dot
        s.px, s.py, s.pz = s.cx + s.length_m * ex, s.cy + s.length_m * ey, s.length_m * ez
        corr = rd - s.length_rate_mps
        s.vpx -= corr * ex
        s.vpy -= corr * ey
        s.vpz -= corr * ez

    # -- what the sensors and tests read --------------------------------------------------
    def unit_vector(self) -> tuple[float, float, float]:
        s = self.s
        rx, ry, rz = s.px - s.cx, s.py - s.cy, s.pz
        r = math.sqrt(rx * rx + ry * ry + rz * rz)
        return rx / r, ry / r, rz / r

    def angles(self) -> tuple[float, float]:
        """theta1 (XZ plane) and theta2 (YZ plane), SPEC section 2."""
        ex, ey, ez = self.unit_vector()
        return math.atan2(ex, -ez), math.atan2(ey, -ez)

    def energy_J(self) -> float:
        """Payload kinetic + potential energy (carts excluded)."""
        s = self.s
        return 0.5 * self.m * (s.vpx ** 2 + s.vpy ** 2 + s.vpz ** 2) + self.m * G * s.pz
