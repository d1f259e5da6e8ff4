"""The native plant's step in C: PX4LikePlant.step's float path (rate PID, mixer, motors, the
allocation product, RK4 of the core dynamics) operation for operation, compiled by
harness.core.cbuild without contraction or fast-math, so that its states are the Python path's
bit for bit (tests/unit/test_plant.py steps both through random commands and effects). One call
a plant step, through ctypes, on three float64 buffers allocated once:

- `state` (24,): the rigid-body state x (13,), the four lagged motor commands, the rate PID's
  integral (3,) and previous rate (3,), and 1.0 once a previous rate exists;
- `inp` (16,): 1.0 for CTBR (0.0 for a wrench), the collective thrust, the body rates or
  torques (3,), dt_s, the motor lag's alpha, the effect's force (3,), torque (3,) and air
  velocity (3,);
- `par` (65,): the rate gains per axis (p, i, d, ff, i_limit, inertia), the mixer's four columns,
  the motor range, the allocation rows, the thrust map with its range, the rigid-body model.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

from harness.core.cbuild import shared_library

N_STATE, N_INPUT, N_PARAMS = 24, 16, 65

SOURCE = r"""
#include <math.h>

/* each max, min and clip as Python's builtins take them (px4_like._max4, _min4, _clip) */
static double max4(double a, double b, double c, double d) {
    a = b > a ? b : a; a = c > a ? c : a; return d > a ? d : a;
}
static double min4(double a, double b, double c, double d) {
    a = b < a ? b : a; a = c < a ? c : a; return d < a ? d : a;
}
static double clip(double x, double lo, double hi) {
    x = lo > x ? lo : x; return hi < x ? hi : x;
}

static double axis(const double *g, double sp, double w, double rate_dot, double *integral, double dt) {
    double p = g[0], i = g[1], d = g[2], ff = g[3], lim = g[4], inertia = g[5];
    double err = sp - w;
    double integ = *integral + i * err * dt;
    integ = -lim > integ ? -lim : integ;
    integ = lim < integ ? lim : integ;
    *integral = integ;
    return inertia * (p * err + integ - d * rate_dot + ff * sp);
}

static void mix4(const double *cols, double lo, double hi, double thrust, double tx, double ty, double tz,
                 double *out) {
    const double *a = cols, *b = cols + 4, *c = cols + 8, *y = cols + 12;
    double r[4], m[4], yaw[4];
    for (int k = 0; k < 4; k++) r[k] = b[k] * tx + c[k] * ty;
    double spread = max4(r[0], r[1], r[2], r[3]) - min4(r[0], r[1], r[2], r[3]);
    if (spread > hi - lo) {
        double f = (hi - lo) / spread;
        for (int k = 0; k < 4; k++) r[k] = r[k] * f;
    }
    for (int k = 0; k < 4; k++) m[k] = a[k] * thrust + r[k];
    double top = max4(m[0], m[1], m[2], m[3]);
    if (top > hi) {
        double shift = top - hi;
        for (int k = 0; k < 4; k++) m[k] = m[k] - shift;
    }
    double bottom = min4(m[0], m[1], m[2], m[3]);
    if (bottom < lo) {
        double shift = lo - bottom;
        for (int k = 0; k < 4; k++) m[k] = m[k] + shift;
    }
    for (int k = 0; k < 4; k++) yaw[k] = y[k] * tz;
    double scale = 1.0;
    for (int k = 0; k < 4; k++) {
        double v;
        if (yaw[k] > 0) {
            double room = hi - m[k];
            room = room < 0.0 ? 0.0 : room;
            v = room / yaw[k];
            scale = v < scale ? v : scale;
        } else if (yaw[k] < 0) {
            double room = m[k] - lo;
            room = room < 0.0 ? 0.0 : room;
            v = room / -yaw[k];
            scale = v < scale ? v : scale;
        }
    }
    for (int k = 0; k < 4; k++) out[k] = clip(m[k] + scale * yaw[k], lo, hi);
}

static void deriv(const double *s, double thrust, double tx, double ty, double tz, const double *md,
                  const double *fd, const double *td, const double *air, double *o) {
    double m = md[0], g = md[1], jx = md[2], jy = md[3], jz = md[4], dx = md[5], dy = md[6], dz = md[7];
    double vx = s[3], vy = s[4], vz = s[5];
    double rx = vx - air[0], ry = vy - air[1], rz = vz - air[2];
    double qw = s[6], qx = s[7], qy = s[8], qz = s[9];
    double wx = s[10], wy = s[11], wz = s[12];
    double r00 = 1 - 2 * (qy * qy + qz * qz);
    double r01 = 2 * (qx * qy - qw * qz);
    double r02 = 2 * (qx * qz + qw * qy);
    double r10 = 2 * (qx * qy + qw * qz);
    double r11 = 1 - 2 * (qx * qx + qz * qz);
    double r12 = 2 * (qy * qz - qw * qx);
    double r20 = 2 * (qx * qz - qw * qy);
    double r21 = 2 * (qy * qz + qw * qx);
    double r22 = 1 - 2 * (qx * qx + qy * qy);
    double fx = -dx * (r00 * rx + r10 * ry + r20 * rz);
    double fy = -dy * (r01 * rx + r11 * ry + r21 * rz);
    double fz = thrust - dz * (r02 * rx + r12 * ry + r22 * rz);
    fx += fd[0]; fy += fd[1]; fz += fd[2];
    tx += td[0]; ty += td[1]; tz += td[2];
    o[0] = vx; o[1] = vy; o[2] = vz;
    o[3] = (r00 * fx + r01 * fy + r02 * fz) / m;
    o[4] = (r10 * fx + r11 * fy + r12 * fz) / m;
    o[5] = (r20 * fx + r21 * fy + r22 * fz) / m - g;
    o[6] = 0.5 * (-qx * wx - qy * wy - qz * wz);
    o[7] = 0.5 * (qw * wx + qy * wz - qz * wy);
    o[8] = 0.5 * (qw * wy - qx * wz + qz * wx);
    o[9] = 0.5 * (qw * wz + qx * wy - qy * wx);
    o[10] = (tx - (wy * jz * wz - wz * jy * wy)) / jx;
    o[11] = (ty - (wz * jx * wx - wx * jz * wz)) / jy;
    o[12] = (tz - (wx * jy * wy - wy * jx * wx)) / jz;
}

void px4_like_step(double *st, const double *in, const double *par) {
    double *x = st, *motor = st + 13, *integral = st + 17, *prev = st + 20;
    double thrust = in[1], dt = in[5], alpha = in[6];
    const double *fd = in + 7, *td = in + 10, *air = in + 13;
    double tau[3];
    if (in[0] != 0.0) {
        int first = st[23] == 0.0; /* no previous rate: no derivative term */
        double dx = first ? 0.0 : (x[10] - prev[0]) / dt;
        double dy = first ? 0.0 : (x[11] - prev[1]) / dt;
        double dz = first ? 0.0 : (x[12] - prev[2]) / dt;
        tau[0] = axis(par + 0, in[2], x[10], dx, integral + 0, dt);
        tau[1] = axis(par + 6, in[3], x[11], dy, integral + 1, dt);
        tau[2] = axis(par + 12, in[4], x[12], dz, integral + 2, dt);
        prev[0] = x[10]; prev[1] = x[11]; prev[2] = x[12];
        st[23] = 1.0;
    } else {
        tau[0] = in[2]; tau[1] = in[3]; tau[2] = in[4];
    }
    double sp[4], thr[4];
    mix4(par + 18, par[34], par[35], thrust, tau[0], tau[1], tau[2], sp);
    const double *map = par + 52;
    double c2 = map[0], c1 = map[1], c0 = map[2], t_lo = map[3], t_hi = map[4];
    for (int k = 0; k < 4; k++) {
        double f = t_lo > sp[k] ? t_lo : sp[k];
        f = t_hi < f ? t_hi : f;
        double disc = c1 * c1 + 4 * c2 * (f - c0);
        disc = sqrt(disc < 0.0 ? 0.0 : disc);
        double u = 2 * (f - c0) / (c1 + disc);
        u = u < 0.0 ? 0.0 : u;
        u = u > 1.0 ? 1.0 : u;
        double mc = motor[k] + alpha * (u - motor[k]);
        motor[k] = mc;
        double v = mc < 0.0 ? 0.0 : mc;
        v = v > 1.0 ? 1.0 : v;
        f = c2 * v * v + c1 * v + c0;
        f = t_lo > f ? t_lo : f;
        thr[k] = t_hi < f ? t_hi : f;
    }
    double w[4];
    const double *rows = par + 36;
    for (int k = 0; k < 4; k++) {
        const double *r = rows + 4 * k;
        w[k] = (r[0] * thr[0] + r[2] * thr[2]) + (r[1] * thr[1] + r[3] * thr[3]);
    }
    const double *md = par + 57;
    double k1[13], k2[13], k3[13], k4[13], s[13];
    double h = 0.5 * dt;
    deriv(x, w[0], w[1], w[2], w[3], md, fd, td, air, k1);
    for (int j = 0; j < 13; j++) s[j] = x[j] + h * k1[j];
    deriv(s, w[0], w[1], w[2], w[3], md, fd, td, air, k2);
    for (int j = 0; j < 13; j++) s[j] = x[j] + h * k2[j];
    deriv(s, w[0], w[1], w[2], w[3], md, fd, td, air, k3);
    for (int j = 0; j < 13; j++) s[j] = x[j] + dt * k3[j];
    deriv(s, w[0], w[1], w[2], w[3], md, fd, td, air, k4);
    double c = dt / 6.0;
    for (int j = 0; j < 13; j++) x[j] = x[j] + c * (k1[j] + 2 * k2[j] + 2 * k3[j] + k4[j]);
    double q0 = x[6], q1 = x[7], q2 = x[8], q3 = x[9];
    double n = sqrt(((q0 * q0 + q1 * q1) + q2 * q2) + q3 * q3);
    x[6] = q0 / n; x[7] = q1 / n; x[8] = q2 / n; x[9] = q3 / n;
}
"""


def _load(lib: Path) -> Any:
    dll = ctypes.CDLL(str(lib))
    fn = dll.px4_like_step
    fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    fn.restype = None
    return fn


def load_step() -> tuple[Any | None, str]:
    """(px4_like_step(state, inp, par) taking the buffers' addresses, "c"), or (None, why not)."""
    return shared_library(SOURCE, "px4_like_step", "plants", _load)
