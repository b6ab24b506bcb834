"""The per-sample loop of the 15-state error-state Kalman filter (compiled with numba).

State: position p, velocity v (navigation frame, z up), attitude C (body to navigation), accelerometer
bias b_a and gyroscope bias b_g (body frame). Error state δx = (δp, δv, δθ, δb_a, δb_g) with
x_true = x_est + δx, C_true = exp([δθ]×) C_est and b_true = b_est + δb. Measurements: zero velocity
(ZUPT) at stance samples, zero angular rate (ZARU) at rest samples, and the heuristic drift
elimination (HDE) of the walking direction at the start of a stance. :mod:`.ins` is the caller.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# indices of the packed noise vector (see ins.run_ins)
SIGMA_ACC, SIGMA_GYRO, ACC_BIAS_WALK, GYRO_BIAS_WALK, ACC_BIAS0, GYRO_BIAS0, SIGMA_ZUPT, SIGMA_ZARU = range(8)
# indices of the packed HDE vector
HDE_DIRECTIONS, HDE_GATE, HDE_SIGMA, HDE_STRAIGHT, HDE_MIN_STEP, HDE_LEARN = range(6)


@njit(cache=True)
def skew3(v):
    """[v]× of one 3-vector."""
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2] = -v[2], v[1]
    out[1, 0], out[1, 2] = v[2], -v[0]
    out[2, 0], out[2, 1] = -v[1], v[0]
    return out


@njit(cache=True)
def _mm(A, B):
    """A B for small matrices, without a BLAS call (its overhead dominates at 3 × 3)."""
    out = np.zeros((A.shape[0], B.shape[1]))
    for r in range(A.shape[0]):
        for k in range(A.shape[1]):
            a = A[r, k]
            for c in range(B.shape[1]):
                out[r, c] += a * B[k, c]
    return out


@njit(cache=True)
def _mv(A, x):
    """A x for a small matrix."""
    out = np.zeros(A.shape[0])
    for r in range(A.shape[0]):
        for k in range(A.shape[1]):
            out[r] += A[r, k] * x[k]
    return out


@njit(cache=True)
def _inv3(S):
    """Inverse of a 3 × 3 matrix by cofactors."""
    inv = np.empty((3, 3))
    inv[0, 0] = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
    inv[0, 1] = S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]
    inv[0, 2] = S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]
    inv[1, 0] = S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]
    inv[1, 1] = S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]
    inv[1, 2] = S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]
    inv[2, 0] = S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]
    inv[2, 1] = S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]
    inv[2, 2] = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
    return inv / (S[0, 0] * inv[0, 0] + S[0, 1] * inv[1, 0] + S[0, 2] * inv[2, 0])


@njit(cache=True)
def exp_so3(phi):
    """Rodrigues: the rotation matrix exp([φ]×), written out (no temporaries)."""
    x, y, z = phi[0], phi[1], phi[2]
    angle2 = x * x + y * y + z * z
    if angle2 < 1e-18:
        a, b = 1.0, 0.5
    else:
        angle = np.sqrt(angle2)
        a, b = np.sin(angle) / angle, (1.0 - np.cos(angle)) / angle2
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - b * (y * y + z * z)
    R[1, 1] = 1.0 - b * (x * x + z * z)
    R[2, 2] = 1.0 - b * (x * x + y * y)
    R[0, 1] = b * x * y - a * z
    R[1, 0] = b * x * y + a * z
    R[0, 2] = b * x * z + a * y
    R[2, 0] = b * x * z - a * y
    R[1, 2] = b * y * z - a * x
    R[2, 1] = b * y * z + a * x
    return R


@njit(cache=True)
def _wrap(a):
    """Angle wrapped to [−π, π)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@njit(cache=True)
def _block_update(P, start, z, variance):
    """Kalman update with H selecting the 3 states from ``start``; returns δx, updates P in place."""
    HP = P[start:start + 3, :].copy()
    S = HP[:, start:start + 3] + variance * np.eye(3)
    K = _mm(HP.T, _inv3(S))
    P -= _mm(K, HP)
    _symmetrise(P)
    return _mv(K, z)


@njit(cache=True)
def _scalar_update(P, index, z, variance):
    """Kalman update of one measured error state; returns δx, updates P in place."""
    HP = P[index, :].copy()
    K = HP / (HP[index] + variance)
    P -= np.outer(K, HP)
    _symmetrise(P)
    return K * z


@njit(cache=True)
def _symmetrise(P):
    n = P.shape[0]
    for r in range(n):
        for c in range(r + 1, n):
            m = 0.5 * (P[r, c] + P[c, r])
            P[r, c] = m
            P[c, r] = m


@njit(cache=True)
def _propagate(P, FP, h, f_n, C, q):
    """P ← F P Fᵀ + diag(q) for F = I + A·h, A's non-zero blocks: (p, v) = I, (v, θ) = −[f_n]×,
    (v, b_a) = −C, (θ, b_g) = −C (written out by block: 15 × 15 products cost more than the loop)."""
    M1 = -skew3(f_n) * h
    M2 = -C * h
    FP[:, :] = P  # F P = P + A P (FP: scratch)
    for c in range(15):
        for r in range(3):
            FP[r, c] += h * P[3 + r, c]
            acc = 0.0
            rot = 0.0
            for k in range(3):
                acc += M1[r, k] * P[6 + k, c] + M2[r, k] * P[9 + k, c]
                rot += M2[r, k] * P[12 + k, c]
            FP[3 + r, c] += acc
            FP[6 + r, c] += rot
    P[:, :] = FP  # (F P) Fᵀ = F P + (F P) Aᵀ
    for r in range(15):
        for c in range(3):
            P[r, c] += h * FP[r, 3 + c]
            acc = 0.0
            rot = 0.0
            for k in range(3):
                acc += FP[r, 6 + k] * M1[c, k] + FP[r, 9 + k] * M2[c, k]
                rot += FP[r, 12 + k] * M2[c, k]
            P[r, 3 + c] += acc
            P[r, 6 + c] += rot
    for k in range(15):
        P[k, k] += q[k]


@njit(cache=True)
def _inject(dx, p, v, C, ba, bg):
    """Add the error state to the nominal state (C by the rotation exp([δθ]×))."""
    return p + dx[0:3], v + dx[3:6], _mm(exp_so3(dx[6:9]), C), ba + dx[9:12], bg + dx[12:15]


@njit(cache=True)
def run_filter(t, acc, gyro, zv, stance, rest, C0, g, noise, hde):
    """Strapdown integration with ZUPT (``zv`` samples), ZARU (``rest`` samples) and HDE (at the
    end of each ``stance`` phase) updates, sample by sample.

    HDE: at the end of a stance that follows a walking step (longer than the minimum step) and turns
    the foot less than the straightness limit from the previous stance, the foot's yaw (circular mean
    over the stance's zero-velocity samples) is measured as
    the nearest dominant direction offset + k·2π/directions when within the gate. The offset is the
    circular mean of the first ``learn`` consecutive straight stances (learned online, once).
    Returns positions (N, 3), velocities (N, 3), yaw of the body x axis (N,), biases (N, 6:
    accelerometer then gyroscope), the number of HDE updates and the offset (nan if never learned).
    """
    n = len(t)
    pos = np.empty((n, 3))
    vel = np.empty((n, 3))
    yaw = np.empty(n)
    bias = np.empty((n, 6))
    C = C0.copy()
    p = np.zeros(3)
    v = np.zeros(3)
    ba = np.zeros(3)
    bg = np.zeros(3)
    gvec = np.array([0.0, 0.0, -g])
    P = np.zeros((15, 15))
    for k in range(3):
        P[k, k] = 1e-8
        P[3 + k, 3 + k] = 1e-6
        P[6 + k, 6 + k] = np.radians(0.1) ** 2
        P[9 + k, 9 + k] = noise[ACC_BIAS0] ** 2
        P[12 + k, 12 + k] = noise[GYRO_BIAS0] ** 2
    P[8, 8] = 1e-12  # yaw starts at 0 by definition of the INS frame
    FP = np.empty((15, 15))
    q = np.zeros(15)
    r_zupt = noise[SIGMA_ZUPT] ** 2
    r_zaru = noise[SIGMA_ZARU] ** 2
    directions = int(hde[HDE_DIRECTIONS])
    learn = int(hde[HDE_LEARN])
    offset = np.nan
    step_from = np.zeros(2)
    last_yaw = np.nan
    straight = 0
    votes = 0j
    stance_yaw = 0j
    n_hde = 0
    for i in range(n):
        h = t[i] - t[i - 1] if i else (t[1] - t[0] if n > 1 else 0.0)
        w = gyro[i] - bg
        C = _mm(C, exp_so3(w * h))
        f_n = _mv(C, acc[i] - ba)
        for k in range(3):
            a = f_n[k] + gvec[k]
            p[k] += v[k] * h + 0.5 * a * h * h
            v[k] += a * h
        q[3:6] = noise[SIGMA_ACC] ** 2 * h
        q[6:9] = noise[SIGMA_GYRO] ** 2 * h
        q[9:12] = noise[ACC_BIAS_WALK] ** 2 * h
        q[12:15] = noise[GYRO_BIAS_WALK] ** 2 * h
        _propagate(P, FP, h, f_n, C, q)
        if zv[i] or rest[i]:
            dx = np.zeros(15)
            if zv[i]:
                dx += _block_update(P, 3, -v, r_zupt)
            if rest[i] and r_zaru > 0:
                dx += _block_update(P, 12, w - dx[12:15], r_zaru)  # ω_true = w − δb_g = 0
            p, v, C, ba, bg = _inject(dx, p, v, C, ba, bg)
        if zv[i]:
            stance_yaw += np.exp(1j * np.arctan2(C[1, 0], C[0, 0]))
        if directions > 0 and stance[i] and (i == n - 1 or not stance[i + 1]):
            d = p[:2] - step_from
            if np.sqrt(d[0] ** 2 + d[1] ** 2) > hde[HDE_MIN_STEP]:
                psi = np.angle(stance_yaw) if stance_yaw != 0 else np.arctan2(C[1, 0], C[0, 0])
                if np.abs(_wrap(psi - last_yaw)) < hde[HDE_STRAIGHT]:  # false while last_yaw is nan
                    straight += 1
                    votes += np.exp(1j * directions * psi)
                else:
                    straight = 0
                    votes = np.exp(1j * directions * psi)
                if np.isnan(offset) and straight + 1 >= learn:
                    offset = np.angle(votes) / directions
                elif not np.isnan(offset) and straight:
                    e = _wrap(directions * (psi - offset)) / directions
                    if np.abs(e) < hde[HDE_GATE]:
                        dx = _scalar_update(P, 8, -e, hde[HDE_SIGMA] ** 2)
                        p, v, C, ba, bg = _inject(dx, p, v, C, ba, bg)
                        n_hde += 1
                last_yaw = psi
            step_from[:] = p[:2]
        if not stance[i]:
            stance_yaw = 0j
        pos[i] = p
        vel[i] = v
        yaw[i] = np.arctan2(C[1, 0], C[0, 0])
        bias[i, :3] = ba
        bias[i, 3:] = bg
    return pos, vel, yaw, bias, n_hde, offset
