"""The batched engine's compiled kernel: N vehicles, each flown from start to end in one call.

One law, not two: every function here is a line-by-line port of a scalar core, with the same
operations in the same order, so that a flight here and the same flight on the scalar cores agree
to the last bit where the arithmetic allows (test_batch_conformance pins them to 1e-9):

  plant      quad_sim_node.rigid_body.RigidBodyPlant (eqs. 1-3, 6 in ENU/FLU, RK4, ground contact)
  motors     quad_sim_node.motors.MotorSet (per-motor lag and limits, allocation)
  mocap      quad_sim_node.mocap.MocapSensor (rate, latency, jitter, the driver's poll instants,
             angular velocity in the world or body frame, noise, dropouts, outage), with
             CPython's random.Random (MT19937 + gauss) reproduced draw for draw, so a flight's seed
             is the simulator's ``mocap.seed``
  mixer      quad_bridge.mixer.Mixer (priority: yaw, then roll/pitch, then collective)
  control    quad_sosm_control: sosm.SosmController (eqs. 7-20, 38, 44), baselines.PaperSosm,
             tracking.TrackingSosm with flatness, baselines.LeeSe3, baselines.CascadedPid
  harness    quad_bringup.control_bench.run: controller once per released sample (a world-frame ω
             turned to body FLU with the sample's attitude), command held

Frames are the scalar cores' own: the plant and the controllers' interface in ENU/FLU, the SOSM in
the paper's I/A (``frames``: 180° about x). Everything compiled lives in this one file because numba's
on-disk cache is invalidated per file: a kernel calling a changed function of another file would keep
its stale machine code.

Things that are not plain IEEE arithmetic are taken from where CPython takes them: exp, sin, cos,
tan, atan2, log and pow come from the C library (numba calls the same functions), ``x ** 3`` is
written ``math.pow(x, 3.0)`` (CPython's float power; numba would multiply), ``min``/``max`` keep
CPython's tie rule (the first argument wins), ``sum()`` is CPython 3.12's compensated sum
(``py_sum3``), and ``math.hypot``/``math.dist`` are CPython's own correctly rounded vector norm
(``py_norm``), not the C library's hypot.

Arrays (float64 unless said): one row per vehicle of ``W`` (world), ``C`` (controller), ``R``
(reference), with the offsets below; ``law`` int64; ``mt`` int64 (N, 625), the initial state of
each vehicle's random.Random (624 words and the index, ``random.Random(seed).getstate()``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


def _offsets(*sizes: int) -> list[int]:
    out, k = [], 0
    for s in sizes:
        out.append(k)
        k += s
    return out + [k]


# --- world row W: the true vehicle, its motors, the vehicle's mixer, mocap, disturbances, clock --
(W_MASS, W_G, W_J, W_JINV, W_DT, W_ALLOC, W_MOTOR_MAX, W_MOTOR_K, W_MOTOR_INSTANT, W_THRUST_GAIN,
 W_MIX_COLS, W_MIX_LO, W_MIX_HI, W_MOCAP_PERIOD, W_LATENCY, W_JITTER, W_NOISE, W_DROPOUT,
 W_OUTAGE_START, W_OUTAGE_LEN, W_TWIST_WORLD, W_FORCE, W_TORQUE, W_GUST, W_GUST_START, W_GUST_LEN,
 W_CMD_TIMEOUT, W_T_END, W_T0, W_HOVER, W_QUEUE, W_POLL_HZ, W_SIZE) = _offsets(
    1, 1, 9, 9, 1, 16, 1, 1, 1, 4,
    16, 1, 1, 1, 1, 1, 4, 1,
    1, 1, 1, 3, 3, 3, 1, 1,
    1, 1, 1, 1, 1, 1)

# --- controller row C: one layout per law --------------------------------------------------------
LAW_PAPER, LAW_TRACKING, LAW_LEE, LAW_PID = 0, 1, 2, 3
# SOSM gains (paper and tracking mode)
(S_KD, S_GAMMA, S_ALPHA, S_KSD, S_SIGMA_MAX, S_K1, S_K2, S_K1B, S_K2B, S_L1, S_L2, S_MASS, S_G,
 S_SIZE) = _offsets(3, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1)
# tracking mode's position loop, after the SOSM gains
(T_KP, T_KV, T_KI, T_INT_MAX, T_INT_ZONE, T_TILT, T_TMIN, T_TMAX, T_HYST, T_CONSTR, T_END) = [
    S_SIZE + k for k in _offsets(3, 3, 3, 1, 3, 1, 1, 1, 1, 1)]
# Lee SE(3)
(L_MASS, L_G, L_J, L_KX, L_KV, L_KR, L_KW, L_TILT, L_TMAX, L_CONSTR, L_SIZE) = _offsets(1, 1, 9, 3, 3, 3, 3, 1, 1, 1)
# cascaded PID
(P_MASS, P_G, P_POS_P, P_VEL_P, P_VEL_I, P_VEL_D, P_VEL_I_MAX, P_ATT_P, P_RATE_P, P_RATE_I, P_RATE_D,
 P_RATE_I_MAX, P_RATE_MAX, P_TILT, P_TMAX, P_CONSTR, P_SIZE) = _offsets(1, 1, 3, 3, 3, 3, 1, 3, 3, 3, 3, 1, 3, 1, 1, 1)
# *_CONSTR: the attitude construction (flatness.CONSTRUCTIONS)
CONSTR_HEADING, CONSTR_TILT_YAW = 0.0, 1.0
C_SIZE = max(T_END, L_SIZE, P_SIZE)

# --- reference row R --------------------------------------------------------------------------
REF_STEP, REF_CIRCLE, REF_EIGHT, REF_LOOP = 0, 1, 2, 3
(R_KIND, R_START, R_SCORE_FROM, R_CRASH_ERROR, R_P, R_SIZE) = _offsets(1, 3, 1, 1, 12)
# R_P: step: start(3), step(3); circle: centre(3), r, ω, ramp, climb per rad; eight: centre(3), r, ω,
# ramp; loop: x_i, y_i, rise, loop start, loop end, rate, axis is x, recover height, hover thrust

# --- controller state (per vehicle, reset at the start of a flight) ----------------------------
(K_SIGMA, K_ST0, K_SINCE, K_SEGMENT, K_ACTIVE, K_INT, K_SIGN, K_FLIPS, K_VI, K_RI, K_LAST_V,
 K_HAS_V, K_LAST_W, K_HAS_W, K_SIZE) = _offsets(3, 3, 1, 1, 1, 3, 1, 1, 3, 3, 3, 1, 3, 1)

# --- per-vehicle results ----------------------------------------------------------------------
(M_RMS, M_MAX, M_CRASHED, M_REASON, M_CRASH_T, M_ROWS, M_SCORED, M_STEPS, M_CAPTURED, M_DROPPED,
 M_FINAL_ERR, M_SIZE) = _offsets(1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1)
CRASH_NONE, CRASH_GROUND, CRASH_ERROR, CRASH_NON_FINITE = 0, 1, 2, 3

# --- trace rows (one per controller step, for the vehicles that have a trace slot) -------------
(X_T, X_POS, X_VEL, X_Q, X_OMEGA, X_REF, X_THRUST, X_TORQUE, X_STAMP, X_MEAS_POS, X_MOTOR,
 X_SIZE) = _offsets(1, 3, 3, 4, 3, 3, 1, 3, 1, 3, 4)

# mocap queue entry: stamp, release, pos(3), q(4), vel(3), omega(3)
(Q_STAMP, Q_RELEASE, Q_POS, Q_QUAT, Q_VEL, Q_OMEGA, Q_SIZE) = _offsets(1, 1, 3, 4, 3, 3)

MT_N, MT_M = 624, 397
TWOPI = 2.0 * math.pi


# ================================ CPython's random.Random ======================================
@njit(cache=True)
def mt_uint32(mt):
    """genrand_uint32 of CPython's _randommodule.c; mt[624] is the index."""
    if mt[MT_N] >= MT_N:
        for kk in range(MT_N - MT_M):
            y = (mt[kk] & 0x80000000) | (mt[kk + 1] & 0x7fffffff)
            mt[kk] = mt[kk + MT_M] ^ (y >> 1) ^ (0x9908b0df if y & 1 else 0)
        for kk in range(MT_N - MT_M, MT_N - 1):
            y = (mt[kk] & 0x80000000) | (mt[kk + 1] & 0x7fffffff)
            mt[kk] = mt[kk + (MT_M - MT_N)] ^ (y >> 1) ^ (0x9908b0df if y & 1 else 0)
        y = (mt[MT_N - 1] & 0x80000000) | (mt[0] & 0x7fffffff)
        mt[MT_N - 1] = mt[MT_M - 1] ^ (y >> 1) ^ (0x9908b0df if y & 1 else 0)
        mt[MT_N] = 0
    y = mt[mt[MT_N]]
    mt[MT_N] += 1
    y ^= y >> 11
    y ^= (y << 7) & 0x9d2c5680
    y ^= (y << 15) & 0xefc60000
    y ^= y >> 18
    return y & 0xffffffff


@njit(cache=True)
def mt_random(mt):
    """random.random(): genrand_res53."""
    a = mt_uint32(mt) >> 5
    b = mt_uint32(mt) >> 6
    return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def mt_gauss(mt, gnext, mu, sigma):
    """random.gauss(mu, sigma) (Lib/random.py), its cached second value in gnext = [has, value]."""
    if gnext[0] != 0.0:
        z = gnext[1]
        gnext[0] = 0.0
    else:
        x2pi = mt_random(mt) * TWOPI
        g2rad = math.sqrt(-2.0 * math.log(1.0 - mt_random(mt)))
        z = math.cos(x2pi) * g2rad
        gnext[0] = 1.0
        gnext[1] = math.sin(x2pi) * g2rad
    return mu + z * sigma


# ================================ CPython's scalar semantics ===================================
@njit(cache=True, inline="always")
def pmin(a, b):
    """min(a, b): the first argument unless the second is smaller."""
    return b if b < a else a


@njit(cache=True, inline="always")
def pmax(a, b):
    return b if b > a else a


@njit(cache=True, inline="always")
def _neumaier(f, c, x):
    t = f + x
    if abs(f) >= abs(x):
        c += (f - t) + x
    else:
        c += (x - t) + f
    return t, c


@njit(cache=True)
def py_sum3(x0, x1, x2):
    """sum((x0, x1, x2)) of CPython >= 3.12: start 0, then Neumaier's compensated summation."""
    f, c = _neumaier(0.0 + x0, 0.0, x1)
    f, c = _neumaier(f, c, x2)
    return f + c if c != 0.0 and math.isfinite(c) else f


@njit(cache=True)
def py_sum4(x0, x1, x2, x3):
    f, c = _neumaier(0.0 + x0, 0.0, x1)
    f, c = _neumaier(f, c, x2)
    f, c = _neumaier(f, c, x3)
    return f + c if c != 0.0 and math.isfinite(c) else f


@njit(cache=True, inline="always")
def _dl_mul(x, y):
    # exact product x*y = hi + lo (Dekker/Veltkamp: the same lo as CPython's fma(x, y, -hi))
    hi = x * y
    c = 134217729.0 * x
    xh = c - (c - x)
    xl = x - xh
    c = 134217729.0 * y
    yh = c - (c - y)
    yl = y - yh
    lo = ((xh * yh - hi) + xh * yl + xl * yh) + xl * yl
    return hi, lo


@njit(cache=True)
def py_norm(a, b, c):
    """CPython's vector_norm (math.hypot(a, b) with c = 0, math.dist in 3-D), finite inputs."""
    a, b, c = abs(a), abs(b), abs(c)
    mx = 0.0
    if a > mx:
        mx = a
    if b > mx:
        mx = b
    if c > mx:
        mx = c
    if math.isinf(mx) or mx == 0.0:
        return mx
    _, e = math.frexp(mx)
    if e < -1023:
        return math.sqrt(a * a + b * b + c * c)      # subnormal inputs: never met in flight
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for x in (a, b, c):
        x *= scale
        hi, lo = _dl_mul(x, x)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _dl_mul(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale


# ================================ quaternions (quad_sosm_control.quaternion) ====================
@njit(cache=True, inline="always")
def qmul(pw, px, py, pz, qw, qx, qy, qz):
    return (pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw)


@njit(cache=True)
def qrotate(w, x, y, z, vx, vy, vz):
    """quaternion.rotate: v_a = R(q_ab) v_b without the matrix."""
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


@njit(cache=True)
def q_ia_from_enu_flu(w, x, y, z):
    """frames.q_ia_from_q_enu_flu: Q_FLIP_X ⊗ q ⊗ Q_FLIP_X*."""
    a = qmul(0.0, 1.0, 0.0, 0.0, w, x, y, z)
    return qmul(a[0], a[1], a[2], a[3], 0.0, -1.0, -0.0, -0.0)


@njit(cache=True)
def q_enu_flu_from_ia(w, x, y, z):
    a = qmul(0.0, -1.0, -0.0, -0.0, w, x, y, z)
    return qmul(a[0], a[1], a[2], a[3], 0.0, 1.0, 0.0, 0.0)


@njit(cache=True)
def from_rotmat(m00, m01, m02, m10, m11, m12, m20, m21, m22):
    """quaternion.from_rotmat (Shepperd), w >= 0."""
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q0, q1, q2, q3 = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q0, q1, q2, q3 = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q0, q1, q2, q3 = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q0, q1, q2, q3 = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    q0, q1, q2, q3 = q0 / n, q1 / n, q2 / n, q3 / n
    if q0 >= 0.0:
        return q0, q1, q2, q3
    return -q0, -q1, -q2, -q3


@njit(cache=True)
def to_rotmat(w, x, y, z):
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


@njit(cache=True, inline="always")
def cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


# ================================ plant (quad_sim_node.rigid_body) ==============================
@njit(cache=True, inline="always")
def _deriv(x, W, thrust, t0, t1, t2, f0, f1, f2, out):
    vx, vy, vz = x[3], x[4], x[5]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    m = W[W_MASS]
    bzx = 2.0 * (qx * qz + qw * qy)
    bzy = 2.0 * (qy * qz - qw * qx)
    bzz = 1.0 - 2.0 * (qx * qx + qy * qy)
    out[0], out[1], out[2] = vx, vy, vz
    out[3] = (thrust * bzx + f0) / m
    out[4] = (thrust * bzy + f1) / m
    out[5] = (thrust * bzz + f2) / m - W[W_G]
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    j = W_J
    hx = W[j] * wx + W[j + 1] * wy + W[j + 2] * wz
    hy = W[j + 3] * wx + W[j + 4] * wy + W[j + 5] * wz
    hz = W[j + 6] * wx + W[j + 7] * wy + W[j + 8] * wz
    rx = t0 - (wy * hz - wz * hy)
    ry = t1 - (wz * hx - wx * hz)
    rz = t2 - (wx * hy - wy * hx)
    ji = W_JINV
    out[10] = W[ji] * rx + W[ji + 1] * ry + W[ji + 2] * rz
    out[11] = W[ji + 3] * rx + W[ji + 4] * ry + W[ji + 5] * rz
    out[12] = W[ji + 6] * rx + W[ji + 7] * ry + W[ji + 8] * rz


@njit(cache=True, inline="always")
def plant_step(x, W, on_ground, thrust_n, tq0, tq1, tq2, f0, f1, f2, d0, d1, d2, k, tmp):
    """RigidBodyPlant.step without the clock (the caller advances t); returns on_ground.
    k: (4, 13) stage derivatives, tmp: (13,) stage state."""
    thrust = thrust_n if thrust_n > 0.0 else 0.0
    if on_ground:
        qx, qy = x[7], x[8]
        lift = thrust * (1.0 - 2.0 * (qx * qx + qy * qy)) + f2 - W[W_MASS] * W[W_G]
        if lift <= 0.0:
            return True
    t0, t1, t2 = tq0 + d0, tq1 + d1, tq2 + d2
    h = W[W_DT]
    _deriv(x, W, thrust, t0, t1, t2, f0, f1, f2, k[0])
    for i in range(13):
        tmp[i] = x[i] + 0.5 * h * k[0, i]
    _deriv(tmp, W, thrust, t0, t1, t2, f0, f1, f2, k[1])
    for i in range(13):
        tmp[i] = x[i] + 0.5 * h * k[1, i]
    _deriv(tmp, W, thrust, t0, t1, t2, f0, f1, f2, k[2])
    for i in range(13):
        tmp[i] = x[i] + h * k[2, i]
    _deriv(tmp, W, thrust, t0, t1, t2, f0, f1, f2, k[3])
    h6 = h / 6.0
    for i in range(13):
        x[i] = x[i] + h6 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
    n = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= n
    if x[2] <= 0.0:         # touchdown: stop on the plane z = 0
        x[2] = 0.0
        x[3] = x[4] = x[5] = 0.0
        x[10] = x[11] = x[12] = 0.0
        return True
    return False


# ================================ mixer (quad_bridge.mixer) =====================================
@njit(cache=True)
def _max_scale(W, b0, b1, b2, b3, d0, d1, d2, d3):
    lo, hi = W[W_MIX_LO], W[W_MIX_HI]
    s = 1.0
    for b, di in ((b0, d0), (b1, d1), (b2, d2), (b3, d3)):
        if di > 1e-15:
            s = pmin(s, (hi - b) / di)
        elif di < -1e-15:
            s = pmin(s, (lo - b) / di)
    return pmax(0.0, s)


@njit(cache=True)
def mix(W, thrust_n, tx, ty, tz, out):
    """Mixer.mix: per-motor thrusts into out[0:4]."""
    lo, hi = W[W_MIX_LO], W[W_MIX_HI]
    c = W_MIX_COLS            # columns of A⁻¹: c_t, c_x, c_y, c_z, 4 values each
    t = pmin(pmax(thrust_n, 4 * lo), 4 * hi)
    ft = (t * W[c], t * W[c + 1], t * W[c + 2], t * W[c + 3])
    drp = (tx * W[c + 4] + ty * W[c + 8], tx * W[c + 5] + ty * W[c + 9],
           tx * W[c + 6] + ty * W[c + 10], tx * W[c + 7] + ty * W[c + 11])
    s_rp = _max_scale(W, ft[0], ft[1], ft[2], ft[3], drp[0], drp[1], drp[2], drp[3])
    base = (ft[0] + s_rp * drp[0], ft[1] + s_rp * drp[1], ft[2] + s_rp * drp[2], ft[3] + s_rp * drp[3])
    dy = (tz * W[c + 12], tz * W[c + 13], tz * W[c + 14], tz * W[c + 15])
    s_y = _max_scale(W, base[0], base[1], base[2], base[3], dy[0], dy[1], dy[2], dy[3])
    for i in range(4):
        out[i] = pmin(hi, pmax(lo, base[i] + s_y * dy[i]))


# ================================ flatness (quad_sosm_control.flatness) =========================
@njit(cache=True)
def limit_specific_force(x, y, z, g, tilt_max, acc_max):
    z = pmax(z, 0.1 * g)
    hmax = z * math.tan(tilt_max)
    z = pmin(z, acc_max)
    hmax = pmin(hmax, math.sqrt(pmax(0.0, acc_max * acc_max - z * z)))
    h = py_norm(x, y, 0.0)
    if h > hmax:
        x *= hmax / h
        y *= hmax / h
    return x, y, z


@njit(cache=True)
def attitude_from_acceleration(ax, ay, az, yaw):
    n = math.sqrt(ax * ax + ay * ay + az * az)
    z0, z1, z2 = ax / n, ay / n, az / n
    xc0, xc1 = math.cos(yaw), math.sin(yaw)
    y0, y1, y2 = cross(z0, z1, z2, xc0, xc1, 0.0)
    ny = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    if ny < 1e-6:
        x0, x1, x2 = cross(-math.sin(yaw), math.cos(yaw), 0.0, z0, z1, z2)
        nx = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        x0, x1, x2 = x0 / nx, x1 / nx, x2 / nx
        y0, y1, y2 = cross(z0, z1, z2, x0, x1, x2)
    else:
        y0, y1, y2 = y0 / ny, y1 / ny, y2 / ny
        x0, x1, x2 = cross(y0, y1, y2, z0, z1, z2)
    return from_rotmat(x0, y0, z0, x1, y1, z1, x2, y2, z2)


@njit(cache=True)
def attitude_tilt_yaw(ax, ay, az, yaw):
    """flatness.attitude_tilt_yaw: q_tilt ⊗ q_z(ψ)."""
    n = math.sqrt(ax * ax + ay * ay + az * az)
    z0, z1, z2 = ax / n, ay / n, az / n
    w = math.sqrt(pmax(0.0, 2.0 * (1.0 + z2)))
    if w > 1e-9:
        t0, t1, t2, t3 = 0.5 * w, -z1 / w, z0 / w, 0.0
    else:
        t0, t1, t2, t3 = 0.0, 1.0, 0.0, 0.0
    return qmul(t0, t1, t2, t3, math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


@njit(cache=True)
def attitude(ax, ay, az, yaw, construction):
    """flatness.CONSTRUCTIONS[construction]."""
    if construction == CONSTR_TILT_YAW:
        return attitude_tilt_yaw(ax, ay, az, yaw)
    return attitude_from_acceleration(ax, ay, az, yaw)


@njit(cache=True)
def body_rate_feedforward(ax, ay, az, jx, jy, jz, yaw, yaw_rate, construction):
    eps = 2e-5
    qa = attitude(ax - eps * jx, ay - eps * jy, az - eps * jz, yaw - eps * yaw_rate, construction)
    qb = attitude(ax + eps * jx, ay + eps * jy, az + eps * jz, yaw + eps * yaw_rate, construction)
    d0, d1, d2, d3 = qmul(qa[0], -qa[1], -qa[2], -qa[3], qb[0], qb[1], qb[2], qb[3])
    if d0 < 0.0:
        d0, d1, d2, d3 = -d0, -d1, -d2, -d3
    n = math.sqrt(d1 * d1 + d2 * d2 + d3 * d3)
    if n < 1e-15:
        return 0.0, 0.0, 0.0
    k = 2.0 * math.atan2(n, d0) / n / (2.0 * eps)
    return d1 * k, d2 * k, d3 * k


# ================================ the controllers ==============================================
@njit(cache=True)
def sosm_step(C, ks, p0, p1, p2, v0, v1, v2, q0, q1, q2, q3, w1, w2, w3,
              xd, yd, zd, d0, d1, d2, d3, wd1, wd2, wd3, position_control, segment, dt):
    """SosmController.step in the paper's frames; returns (τ = τ_a + τ_p (3), T, τ_a (3))."""
    alpha = C[S_ALPHA]
    e1 = -q0 * d1 + d0 * q1 + (q2 * d3 - q3 * d2)
    e2 = -q0 * d2 + d0 * q2 + (q3 * d1 - q1 * d3)
    e3 = -q0 * d3 + d0 * q3 + (q1 * d2 - q2 * d1)
    s1 = (w1 - wd1) + alpha * e1          # (7), (14)
    s2 = (w2 - wd2) + alpha * e2
    s3 = (w3 - wd3) + alpha * e3
    if ks[K_ACTIVE] == 0.0 or segment != ks[K_SEGMENT]:     # t0 of eq. 15
        ks[K_ACTIVE] = 1.0
        ks[K_SEGMENT] = segment
        ks[K_ST0], ks[K_ST0 + 1], ks[K_ST0 + 2] = s1, s2, s3
        ks[K_SINCE] = 0.0
    else:
        ks[K_SINCE] += dt
    decay = math.exp(-C[S_KSD] * ks[K_SINCE])
    sq1 = s1 - ks[K_ST0] * decay          # (15), (13)
    sq2 = s2 - ks[K_ST0 + 1] * decay
    sq3 = s3 - ks[K_ST0 + 2] * decay
    smax = C[S_SIGMA_MAX]
    for i, sq in ((0, sq1), (1, sq2), (2, sq3)):            # (12), bounded
        sg = 1.0 if sq > 0.0 else (-1.0 if sq < 0.0 else 0.0)
        ks[K_SIGMA + i] = pmin(smax, pmax(-smax, ks[K_SIGMA + i] + sg * dt))
    sr1 = sq1 + C[S_GAMMA] * ks[K_SIGMA]                    # (17)
    sr2 = sq2 + C[S_GAMMA + 1] * ks[K_SIGMA + 1]
    sr3 = sq3 + C[S_GAMMA + 2] * ks[K_SIGMA + 2]
    ta1, ta2, ta3 = -C[S_KD] * sr1, -C[S_KD + 1] * sr2, -C[S_KD + 2] * sr3   # (20)
    if position_control:
        tp1 = -C[S_K1] * v1 - C[S_K2] * (p1 - yd)                      # (38)
        tp2 = C[S_K1B] * v0 + C[S_K2B] * (p0 - xd)
        thrust = C[S_MASS] * (C[S_L1] * v2 + C[S_L2] * (p2 - zd) + C[S_G])  # (44)
    else:
        tp1 = tp2 = 0.0
        thrust = C[S_MASS] * C[S_G]
    return ta1 + tp1, ta2 + tp2, ta3 + 0.0, thrust, ta1, ta2, ta3


@njit(cache=True)
def _sosm_reset(ks):
    for i in range(K_SIGMA, K_ACTIVE + 1):
        ks[i] = 0.0


@njit(cache=True, inline="always")
def _measurement_i(s):
    """The sample's position, velocity (ENU -> I) and body rate (FLU -> A), as frames does."""
    return s[0], -s[1], -s[2], s[3], -s[4], -s[5], s[10], -s[11], -s[12]


@njit(cache=True)
def paper_step(C, ks, s, tg, dt):
    """baselines.PaperSosm.step: (thrust, torque FLU)."""
    p0, p1, p2, v0, v1, v2, w1, w2, w3 = _measurement_i(s)
    q = q_ia_from_enu_flu(s[6], s[7], s[8], s[9])
    if tg[17] != 0.0:
        qd = q_ia_from_enu_flu(tg[18], tg[19], tg[20], tg[21])
        out = sosm_step(C, ks, p0, p1, p2, v0, v1, v2, q[0], q[1], q[2], q[3], w1, w2, w3,
                        p0, p1, p2, qd[0], qd[1], qd[2], qd[3], tg[22], -tg[23], -tg[24], False, tg[16], dt)
    else:
        out = sosm_step(C, ks, p0, p1, p2, v0, v1, v2, q[0], q[1], q[2], q[3], w1, w2, w3,
                        tg[0], -tg[1], -tg[2], 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, True, tg[16], dt)
    return out[3], out[0], -out[1], -out[2]


@njit(cache=True)
def _tracking_axis(C, ks, s, tg, i, dt):
    e = tg[i] - s[i]
    ev = tg[3 + i] - s[3 + i]
    if C[T_KI + i] > 0.0 and abs(e) < C[T_INT_ZONE + i]:
        m = C[T_INT_MAX]
        ks[K_INT + i] = pmin(m, pmax(-m, ks[K_INT + i] + C[T_KI + i] * e * dt))
    return tg[6 + i] + C[T_KP + i] * e + C[T_KV + i] * ev + ks[K_INT + i]


@njit(cache=True)
def tracking_step(C, ks, s, tg, dt):
    """tracking.TrackingSosm.step: (thrust, torque FLU)."""
    p0, p1, p2, v0, v1, v2, w1, w2, w3 = _measurement_i(s)
    q = q_ia_from_enu_flu(s[6], s[7], s[8], s[9])
    if tg[17] != 0.0:
        qde = (tg[18], tg[19], tg[20], tg[21])
        wd = (tg[22], tg[23], tg[24])
        thrust = tg[25]
    else:
        g = C[S_G]
        a0 = _tracking_axis(C, ks, s, tg, 0, dt)       # commanded_acceleration
        a1 = _tracking_axis(C, ks, s, tg, 1, dt)
        a2 = _tracking_axis(C, ks, s, tg, 2, dt)
        a2 += g
        kappa = pmax(0.5, pmin(2.0, (g + ks[K_INT + 2]) / g))
        a0 *= kappa
        a1 *= kappa
        ax, ay, az = limit_specific_force(a0, a1, a2, g, C[T_TILT], C[T_TMAX] / C[S_MASS])
        qde = attitude(ax, ay, az, tg[12], C[T_CONSTR])
        wd = body_rate_feedforward(ax, ay, az, tg[9], tg[10], tg[11], tg[12], tg[13], C[T_CONSTR])
        zb = qrotate(s[6], s[7], s[8], s[9], 0.0, 0.0, 1.0)
        thrust = C[S_MASS] * py_sum3(ax * zb[0], ay * zb[1], az * zb[2])
        thrust = pmin(C[T_TMAX], pmax(C[T_TMIN], thrust))
    qd = q_ia_from_enu_flu(qde[0], qde[1], qde[2], qde[3])
    # short way with hysteresis: σ and S_d belong to the other way round when it flips
    dot = py_sum4(qd[0] * q[0], qd[1] * q[1], qd[2] * q[2], qd[3] * q[3]) * ks[K_SIGN]
    if dot < -C[T_HYST]:
        ks[K_SIGN] = -ks[K_SIGN]
        ks[K_FLIPS] += 1.0
        _sosm_reset(ks)
    if ks[K_SIGN] < 0.0:
        qd = (-qd[0], -qd[1], -qd[2], -qd[3])
    out = sosm_step(C, ks, p0, p1, p2, v0, v1, v2, q[0], q[1], q[2], q[3], w1, w2, w3,
                    p0, p1, p2, qd[0], qd[1], qd[2], qd[3], wd[0], -wd[1], -wd[2], False, tg[16], dt)
    return thrust, out[4], -out[5], -out[6]


@njit(cache=True, inline="always")
def _rdt_r(Rd, R, i, j):
    return py_sum3(Rd[i] * R[j], Rd[3 + i] * R[3 + j], Rd[6 + i] * R[6 + j])


@njit(cache=True)
def lee_step(C, s, tg, dt):
    """baselines.LeeSe3.step: (thrust, torque FLU)."""
    R = to_rotmat(s[6], s[7], s[8], s[9])
    if tg[17] != 0.0:
        qd = (tg[18], tg[19], tg[20], tg[21])
        wd0, wd1, wd2 = tg[22], tg[23], tg[24]
        thrust = tg[25]
    else:
        g = C[L_G]
        a0 = tg[6] + C[L_KX] * (tg[0] - s[0]) + C[L_KV] * (tg[3] - s[3])
        a1 = tg[7] + C[L_KX + 1] * (tg[1] - s[1]) + C[L_KV + 1] * (tg[4] - s[4])
        a2 = tg[8] + C[L_KX + 2] * (tg[2] - s[2]) + C[L_KV + 2] * (tg[5] - s[5])
        f0, f1, f2 = limit_specific_force(a0, a1, a2 + g, g, C[L_TILT], math.inf)
        qd = attitude(f0, f1, f2, tg[12], C[L_CONSTR])
        wd0, wd1, wd2 = body_rate_feedforward(f0, f1, f2, tg[9], tg[10], tg[11], tg[12], tg[13], C[L_CONSTR])
        thrust = pmin(C[L_TMAX], pmax(0.0, C[L_MASS] * py_sum3(f0 * R[2], f1 * R[5], f2 * R[8])))
    Rd = to_rotmat(qd[0], qd[1], qd[2], qd[3])
    # E = R_dᵀ R, row major
    e00, e01, e02 = _rdt_r(Rd, R, 0, 0), _rdt_r(Rd, R, 0, 1), _rdt_r(Rd, R, 0, 2)
    e10, e11, e12 = _rdt_r(Rd, R, 1, 0), _rdt_r(Rd, R, 1, 1), _rdt_r(Rd, R, 1, 2)
    e20, e21, e22 = _rdt_r(Rd, R, 2, 0), _rdt_r(Rd, R, 2, 1), _rdt_r(Rd, R, 2, 2)
    er0 = 0.5 * (e21 - e12)
    er1 = 0.5 * (e02 - e20)
    er2 = 0.5 * (e10 - e01)
    w0, w1, w2 = s[10], s[11], s[12]
    # Ω_d in the body: Eᵀ Ω_d
    b0 = e00 * wd0 + e10 * wd1 + e20 * wd2
    b1 = e01 * wd0 + e11 * wd1 + e21 * wd2
    b2 = e02 * wd0 + e12 * wd1 + e22 * wd2
    ew0, ew1, ew2 = w0 - b0, w1 - b1, w2 - b2
    j = L_J
    jw0 = C[j] * w0 + C[j + 1] * w1 + C[j + 2] * w2
    jw1 = C[j + 3] * w0 + C[j + 4] * w1 + C[j + 5] * w2
    jw2 = C[j + 6] * w0 + C[j + 7] * w1 + C[j + 8] * w2
    g0, g1, g2 = cross(w0, w1, w2, jw0, jw1, jw2)
    c0, c1, c2 = cross(w0, w1, w2, b0, b1, b2)
    tr0 = C[j] * c0 + C[j + 1] * c1 + C[j + 2] * c2
    tr1 = C[j + 3] * c0 + C[j + 4] * c1 + C[j + 5] * c2
    tr2 = C[j + 6] * c0 + C[j + 7] * c1 + C[j + 8] * c2
    m0 = -C[L_KR] * er0 - C[L_KW] * ew0 + g0 - tr0
    m1 = -C[L_KR + 1] * er1 - C[L_KW + 1] * ew1 + g1 - tr1
    m2 = -C[L_KR + 2] * er2 - C[L_KW + 2] * ew2 + g2 - tr2
    return thrust, m0, m1, m2


@njit(cache=True)
def _pid_velocity_axis(C, ks, s, tg, i, dt, have):
    v_sp = tg[3 + i] + C[P_POS_P + i] * (tg[i] - s[i])
    dv = (s[3 + i] - ks[K_LAST_V + i]) / dt if have else 0.0
    e = v_sp - s[3 + i]
    m = C[P_VEL_I_MAX]
    ks[K_VI + i] = pmin(m, pmax(-m, ks[K_VI + i] + C[P_VEL_I + i] * e * dt))
    return tg[6 + i] + C[P_VEL_P + i] * e + ks[K_VI + i] - C[P_VEL_D + i] * dv


@njit(cache=True)
def _pid_rate_axis(C, ks, s, wff, sqe, i, dt, have):
    m = C[P_RATE_MAX + i]
    w_sp = pmin(m, pmax(-m, wff + 2.0 * sqe * C[P_ATT_P + i]))
    dw = (s[10 + i] - ks[K_LAST_W + i]) / dt if have else 0.0
    e = w_sp - s[10 + i]
    mi = C[P_RATE_I_MAX]
    ks[K_RI + i] = pmin(mi, pmax(-mi, ks[K_RI + i] + C[P_RATE_I + i] * e * dt))
    return C[P_RATE_P + i] * e + ks[K_RI + i] - C[P_RATE_D + i] * dw


@njit(cache=True)
def pid_step(C, ks, s, tg, dt):
    """baselines.CascadedPid.step: (thrust, torque FLU)."""
    if tg[17] != 0.0:
        qd = (tg[18], tg[19], tg[20], tg[21])
        wff = (tg[22], tg[23], tg[24])
        thrust = tg[25]
    else:
        have = ks[K_HAS_V] != 0.0 and dt > 0.0
        acc0 = _pid_velocity_axis(C, ks, s, tg, 0, dt, have)
        acc1 = _pid_velocity_axis(C, ks, s, tg, 1, dt, have)
        acc2 = _pid_velocity_axis(C, ks, s, tg, 2, dt, have)
        for i in range(3):
            ks[K_LAST_V + i] = s[3 + i]
        ks[K_HAS_V] = 1.0
        g = C[P_G]
        f0, f1, f2 = limit_specific_force(acc0, acc1, acc2 + g, g, C[P_TILT], math.inf)
        qd = attitude(f0, f1, f2, tg[12], C[P_CONSTR])
        wff = (0.0, 0.0, tg[13])
        zb = qrotate(s[6], s[7], s[8], s[9], 0.0, 0.0, 1.0)
        thrust = pmin(C[P_TMAX], pmax(0.0, C[P_MASS] * py_sum3(f0 * zb[0], f1 * zb[1], f2 * zb[2])))
    qe = qmul(s[6], -s[7], -s[8], -s[9], qd[0], qd[1], qd[2], qd[3])
    sgn = 1.0 if qe[0] >= 0.0 else -1.0
    have_w = ks[K_HAS_W] != 0.0 and dt > 0.0
    tq0 = _pid_rate_axis(C, ks, s, wff[0], sgn * qe[1], 0, dt, have_w)
    tq1 = _pid_rate_axis(C, ks, s, wff[1], sgn * qe[2], 1, dt, have_w)
    tq2 = _pid_rate_axis(C, ks, s, wff[2], sgn * qe[3], 2, dt, have_w)
    for i in range(3):
        ks[K_LAST_W + i] = s[10 + i]
    ks[K_HAS_W] = 1.0
    return thrust, tq0, tq1, tq2


@njit(cache=True)
def controller_reset(ks):
    """Controller.reset() of every law (each reads only its own entries)."""
    for i in range(K_SIZE):
        ks[i] = 0.0
    ks[K_SIGN] = 1.0


@njit(cache=True)
def controller_step(law, C, ks, s, tg, dt):
    if law == LAW_TRACKING:
        return tracking_step(C, ks, s, tg, dt)
    if law == LAW_PAPER:
        return paper_step(C, ks, s, tg, dt)
    if law == LAW_LEE:
        return lee_step(C, s, tg, dt)
    return pid_step(C, ks, s, tg, dt)


# ================================ references (trajectories, references) =========================
@njit(cache=True)
def _phase(w, T, t):
    """trajectories.Phase.at."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if T <= 0.0 or t >= T:
        phi_ramp = w * T / 2.0 if T > 0.0 else 0.0
        return phi_ramp + w * (t - T if T > 0.0 else t), w, 0.0, 0.0
    u = t / T
    return (w * T * (math.pow(u, 3.0) - math.pow(u, 4.0) / 2.0), w * (3 * u * u - 2 * math.pow(u, 3.0)),
            w * (6 * u - 6 * u * u) / T, w * (6 - 12 * u) / (T * T))


@njit(cache=True)
def _harmonic(amp, k, phi, d1, d2, d3, cos):
    """trajectories._harmonic: amp·cos(kφ) (or sin) and three time derivatives."""
    a = k * phi
    c, s = math.cos(a), math.sin(a)
    a1, a2, a3 = k * d1, k * d2, k * d3
    if cos:
        f = (c, -s * a1, -c * a1 * a1 - s * a2, s * math.pow(a1, 3.0) - 3 * c * a1 * a2 - s * a3)
    else:
        f = (s, c * a1, -s * a1 * a1 + c * a2, -c * math.pow(a1, 3.0) - 3 * s * a1 * a2 + c * a3)
    return amp * f[0], amp * f[1], amp * f[2], amp * f[3]


@njit(cache=True)
def reference(R, t, tg):
    """Target at scenario time t into tg: pos(3) vel(3) acc(3) jerk(3) yaw yaw_rate, 16 segment,
    17 attitude target?, 18-21 q_d ENU<-FLU, 22-24 Ω_d FLU, 25 thrust."""
    for i in range(26):
        tg[i] = 0.0
    kind = R[R_KIND]
    p = R_P
    if kind == REF_STEP:
        for i in range(3):
            tg[i] = R[p + i] if t < 0.0 else R[p + i] + R[p + 3 + i]
    elif kind == REF_CIRCLE:
        ph = _phase(R[p + 4], R[p + 5], t)
        x = _harmonic(R[p + 3], 1.0, ph[0], ph[1], ph[2], ph[3], True)
        y = _harmonic(R[p + 3], 1.0, ph[0], ph[1], ph[2], ph[3], False)
        cl = R[p + 6]
        for k in range(4):
            tg[3 * k] = x[k]
            tg[3 * k + 1] = y[k]
            tg[3 * k + 2] = cl * ph[k]
        for i in range(3):
            tg[i] = R[p + i] + tg[i]
    elif kind == REF_EIGHT:
        ph = _phase(R[p + 4], R[p + 5], t)
        x = _harmonic(R[p + 3], 1.0, ph[0], ph[1], ph[2], ph[3], False)
        y = _harmonic(R[p + 3] / 2.0, 2.0, ph[0], ph[1], ph[2], ph[3], False)
        for k in range(4):
            tg[3 * k] = x[k]
            tg[3 * k + 1] = y[k]
        tg[0] = R[p] + tg[0]
        tg[1] = R[p + 1] + tg[1]
        tg[2] = R[p + 2]
    else:                                   # references.PaperLoopReference, as the bench flies it
        x0, y0 = R[p], R[p + 1]
        if t < R[p + 3]:
            tg[0], tg[1], tg[2] = x0, -y0, R[p + 2]
            tg[16] = 0.0
        elif t < R[p + 4]:
            tg[0], tg[1], tg[2] = x0, -y0, R[p + 2]
            rate = R[p + 5]
            ang = rate * (t - R[p + 3])
            sh = math.sin(0.5 * ang) / 1.0
            if R[p + 6] != 0.0:
                qi = (math.cos(0.5 * ang), 1.0 * sh, 0.0 * sh, 0.0 * sh)
                w = (rate * 1.0, rate * 0.0, 0.0)
            else:
                qi = (math.cos(0.5 * ang), 0.0 * sh, 1.0 * sh, 0.0 * sh)
                w = (rate * 0.0, rate * 1.0, 0.0)
            qe = q_enu_flu_from_ia(qi[0], qi[1], qi[2], qi[3])
            tg[17] = 1.0
            tg[18], tg[19], tg[20], tg[21] = qe
            tg[22], tg[23], tg[24] = w[0], -w[1], -w[2]
            tg[25] = R[p + 8]
            tg[16] = 1.0
        else:
            tg[0], tg[1], tg[2] = x0, -y0, R[p + 7]
            tg[16] = 2.0


# ================================ one flight, and the batch ====================================
@njit(cache=True)
def _capture(W, t, x, queue, qn, qhead, mt, gnext, state):
    """MocapSensor.capture; state = [next index, last release, captured, dropped]. Returns qn."""
    state[0] += 1.0
    olen = W[W_OUTAGE_LEN]
    if olen > 0.0 and W[W_OUTAGE_START] <= t < W[W_OUTAGE_START] + olen:
        state[3] += 1.0
        return qn
    p = W[W_DROPOUT]
    if p > 0.0 and mt_random(mt) < p:
        state[3] += 1.0
        return qn
    sp, sa, sv, sw = W[W_NOISE], W[W_NOISE + 1], W[W_NOISE + 2], W[W_NOISE + 3]
    cap = queue.shape[0]
    e = queue[(qhead + qn) % cap]
    e[Q_STAMP] = t
    for i in range(3):
        e[Q_POS + i] = x[i] + mt_gauss(mt, gnext, 0.0, sp) if sp != 0.0 else x[i]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    if sa != 0.0:
        rx = mt_gauss(mt, gnext, 0.0, sa)
        ry = mt_gauss(mt, gnext, 0.0, sa)
        rz = mt_gauss(mt, gnext, 0.0, sa)
        ang = math.sqrt(rx * rx + ry * ry + rz * rz)
        if ang > 0.0:
            k = math.sin(0.5 * ang) / ang
            qw, qx, qy, qz = qmul(qw, qx, qy, qz, math.cos(0.5 * ang), rx * k, ry * k, rz * k)
    e[Q_QUAT], e[Q_QUAT + 1], e[Q_QUAT + 2], e[Q_QUAT + 3] = qw, qx, qy, qz
    for i in range(3):
        e[Q_VEL + i] = x[3 + i] + mt_gauss(mt, gnext, 0.0, sv) if sv != 0.0 else x[3 + i]
    w0, w1, w2 = x[10], x[11], x[12]
    if W[W_TWIST_WORLD] != 0.0:             # mocap._rotate: q ⊗ (0, ω) ⊗ q*
        a = qmul(x[6], x[7], x[8], x[9], 0.0, w0, w1, w2)
        r = qmul(a[0], a[1], a[2], a[3], x[6], -x[7], -x[8], -x[9])
        w0, w1, w2 = r[1], r[2], r[3]
    if sw != 0.0:
        w0 = w0 + mt_gauss(mt, gnext, 0.0, sw)
        w1 = w1 + mt_gauss(mt, gnext, 0.0, sw)
        w2 = w2 + mt_gauss(mt, gnext, 0.0, sw)
    e[Q_OMEGA], e[Q_OMEGA + 1], e[Q_OMEGA + 2] = w0, w1, w2
    j = W[W_JITTER]
    extra = pmin(abs(mt_gauss(mt, gnext, 0.0, j)), 3 * j) if j != 0.0 else 0.0
    release = pmax(t + W[W_LATENCY] + extra, state[1])
    state[1] = release
    hz = W[W_POLL_HZ]
    if hz > 0.0:                            # published at the driver's next poll instant
        release = math.ceil(release * hz - 1e-9) / hz
    e[Q_RELEASE] = release
    state[2] += 1.0
    return qn + 1


@njit(cache=True, inline="always")
def _release(t, queue, qhead, qn, rel, nrel):
    """MocapSensor.released(t): move the due samples to rel; returns (nrel, qhead, qn)."""
    cap = queue.shape[0]
    while qn > 0 and queue[qhead, Q_RELEASE] <= t + 1e-12:
        rel[nrel, :] = queue[qhead, :]
        nrel += 1
        qhead = (qhead + 1) % cap
        qn -= 1
    return nrel, qhead, qn


@njit(cache=True)
def fly_one(law, W, C, R, mt, x, trace, metrics):
    """One flight of quad_bringup.control_bench.run's loop; x = initial plant state (13), updated;
    trace: (rows, X_SIZE) or (0, X_SIZE); metrics: (M_SIZE,)."""
    dt = W[W_DT]
    t_end = W[W_T_END]
    t0 = W[W_T0]
    gnext = np.zeros(2)
    cap = int(W[W_QUEUE])
    queue = np.empty((cap, Q_SIZE))
    rel = np.empty((cap, Q_SIZE))
    qhead, qn = 0, 0
    mstate = np.zeros(4)              # next capture index, last release, captured, dropped
    mstate[1] = -math.inf
    period = W[W_MOCAP_PERIOD]
    k = np.empty((4, 13))
    tmp = np.empty(13)
    ks = np.empty(K_SIZE)
    controller_reset(ks)
    tg = np.empty(26)
    hold = np.empty(26)
    now = np.empty(26)
    s = np.empty(13)
    f = np.empty(4)                   # actual motor thrusts
    c = np.empty(4)                   # motor commands
    mixed = np.empty(4)
    wr = np.empty(4)                  # (T, τ) of the actual motor thrusts
    on_ground = x[2] <= 0.0
    t = 0.0
    hover = W[W_HOVER]
    for i in range(4):
        f[i] = hover / 4
    mix(W, hover, 0.0, 0.0, 0.0, mixed)
    for i in range(4):
        c[i] = pmin(W[W_MOTOR_MAX], pmax(0.0, W[W_THRUST_GAIN + i] * mixed[i]))
    cmd_t = 0.0
    # the target before the scenario starts: hover at the start point (the loop: its t = 0)
    if R[R_KIND] == REF_LOOP:
        reference(R, 0.0, hold)
    else:
        for i in range(26):
            hold[i] = 0.0
        hold[0], hold[1], hold[2] = R[R_START], R[R_START + 1], R[R_START + 2]
    last_stamp = math.nan
    first = True
    rows = 0
    scored = 0
    sumsq = 0.0
    emax = 0.0
    err = 0.0
    steps = 0
    crashed = False
    reason = CRASH_NONE
    crash_t = math.nan
    n_trace = trace.shape[0]
    alloc = W_ALLOC
    while t < t_end and not crashed:
        nrel = 0
        while nrel == 0 and t + dt <= t_end + 1e-9:          # Simulator.advance_to_next_event
            if t >= mstate[0] * period - 1e-9:
                qn = _capture(W, t, x, queue, qn, qhead, mt, gnext, mstate)
            if t - cmd_t > W[W_CMD_TIMEOUT]:
                for i in range(4):
                    c[i] = 0.0
            if W[W_MOTOR_INSTANT] != 0.0:
                for i in range(4):
                    f[i] = c[i]
            else:
                kk = W[W_MOTOR_K]
                for i in range(4):
                    f[i] = f[i] + (c[i] - f[i]) * kk
            for r in range(4):
                a = alloc + 4 * r
                wr[r] = W[a] * f[0] + W[a + 1] * f[1] + W[a + 2] * f[2] + W[a + 3] * f[3]
            gl = W[W_GUST_LEN]
            gust = gl > 0.0 and W[W_GUST_START] <= t < W[W_GUST_START] + gl
            fx, fy, fz = W[W_FORCE], W[W_FORCE + 1], W[W_FORCE + 2]
            if gust:
                fx, fy, fz = fx + W[W_GUST], fy + W[W_GUST + 1], fz + W[W_GUST + 2]
            on_ground = plant_step(x, W, on_ground, wr[0], wr[1], wr[2], wr[3], fx, fy, fz,
                                   W[W_TORQUE], W[W_TORQUE + 1], W[W_TORQUE + 2], k, tmp)
            t += dt
            steps += 1
            nrel, qhead, qn = _release(t, queue, qhead, qn, rel, nrel)
            if t >= mstate[0] * period - 1e-9:          # Simulator.advance_to: capture at the end
                qn = _capture(W, t, x, queue, qn, qhead, mt, gnext, mstate)
            nrel, qhead, qn = _release(t, queue, qhead, qn, rel, nrel)
        if nrel == 0:
            break
        for r in range(nrel):
            e = rel[r]
            ts = e[Q_STAMP] - t0
            if ts >= 0.0:
                reference(R, ts, tg)
            else:
                tg[:] = hold
            dtc = 0.0 if first else e[Q_STAMP] - last_stamp
            first = False
            last_stamp = e[Q_STAMP]
            for i in range(3):
                s[i] = e[Q_POS + i]
                s[3 + i] = e[Q_VEL + i]
                s[10 + i] = e[Q_OMEGA + i]
            for i in range(4):
                s[6 + i] = e[Q_QUAT + i]
            if W[W_TWIST_WORLD] != 0.0:     # the harness: ω FLU = R(q_wb)ᵀ ω ENU, with the sample's q
                s[10], s[11], s[12] = qrotate(s[6], -s[7], -s[8], -s[9], s[10], s[11], s[12])
            thrust, t0_, t1_, t2_ = controller_step(law, C, ks, s, tg, dtc)
            if not (math.isfinite(thrust) and math.isfinite(t0_) and math.isfinite(t1_) and math.isfinite(t2_)):
                crashed, reason, crash_t = True, CRASH_NON_FINITE, t - t0
                break
            mix(W, thrust, t0_, t1_, t2_, mixed)
            for i in range(4):
                c[i] = pmin(W[W_MOTOR_MAX], pmax(0.0, W[W_THRUST_GAIN + i] * mixed[i]))
            cmd_t = t
            tt = t - t0
            if tt >= 0.0:
                reference(R, tt, now)
            else:
                now[:] = tg
            err = py_norm(x[0] - now[0], x[1] - now[1], x[2] - now[2])
            if tt >= R[R_SCORE_FROM]:
                sumsq += err * err
                emax = pmax(emax, err)
                scored += 1
            if rows < n_trace:
                tr = trace[rows]
                tr[X_T] = tt
                for i in range(3):
                    tr[X_POS + i] = x[i]
                    tr[X_VEL + i] = x[3 + i]
                    tr[X_OMEGA + i] = x[10 + i]
                    tr[X_REF + i] = now[i]
                    tr[X_MEAS_POS + i] = e[Q_POS + i]
                for i in range(4):
                    tr[X_Q + i] = x[6 + i]
                    tr[X_MOTOR + i] = f[i]
                tr[X_THRUST] = thrust
                tr[X_TORQUE], tr[X_TORQUE + 1], tr[X_TORQUE + 2] = t0_, t1_, t2_
                tr[X_STAMP] = e[Q_STAMP]
            rows += 1
            if x[2] <= 0.01:
                crashed, reason, crash_t = True, CRASH_GROUND, tt
            elif err > R[R_CRASH_ERROR]:
                crashed, reason, crash_t = True, CRASH_ERROR, tt
            if crashed:
                break
    metrics[M_RMS] = math.sqrt(sumsq / scored) if scored else math.nan
    metrics[M_MAX] = emax if scored else math.nan
    metrics[M_CRASHED] = 1.0 if crashed else 0.0
    metrics[M_REASON] = reason
    metrics[M_CRASH_T] = crash_t
    metrics[M_ROWS] = rows
    metrics[M_SCORED] = scored
    metrics[M_STEPS] = steps
    metrics[M_CAPTURED] = mstate[2]
    metrics[M_DROPPED] = mstate[3]
    metrics[M_FINAL_ERR] = err


@njit(cache=True)
def fly_batch(law, W, C, R, mt, x0, trace_slot, trace, metrics):
    """Every vehicle of the batch, one after the other (they do not interact). trace_slot[i] >= 0
    records vehicle i's rows into trace[trace_slot[i]]."""
    empty = np.empty((0, X_SIZE))
    for i in range(W.shape[0]):
        m = mt[i].copy()
        x = x0[i].copy()
        tr = trace[trace_slot[i]] if trace_slot[i] >= 0 else empty
        fly_one(law[i], W[i], C[i], R[i], m, x, tr, metrics[i])
