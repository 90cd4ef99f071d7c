"""The per-sample MDR-PDR state machine, compiled with numba.

One function, :func:`pdr_process`, consumes a chunk of uniformly sampled acc/gyr/mag samples and
advances a persistent state (orientation filter, MDR detector, yaw-variance model, step
detector, ring buffers). Batch processing (:func:`src.pdr.pipeline.run_pdr`) calls it once on
the whole recording; streaming (:class:`src.pdr.online.StreamingPDR`) calls it on each pushed
chunk. Both execute the same floating-point operations in the same order, so they produce
bit-identical steps. Speed (issue 10; ``benchmarks/bench_pdr.py``): ``atan2`` and the offset's
half-angle ``sin``/``cos`` are the polynomial versions of :mod:`src.pdr.fastmath` (a few ulp from
libm), divisions by a norm are one reciprocal and products, ``|a|`` is computed once per sample
(for the attitude update and the detector), and the per-sample outputs are float32 views of one
buffer (:func:`src.pdr.core.sample_outputs`), and FMA contraction is allowed (``fastmath=
{"contract"}``, nothing else). Contraction is decided per code site, so every sample's attitude
update runs at ONE site (the chunk's first sample in an extra iteration ``c = -1``): the same
rounding however the samples are chunked, streaming = batch bit for bit.

Per sample ``k`` (rate ``fs``, ``dt = 1/fs``):

1. **MDR detector** on the field *before* the update: ``|m_k|`` and the inclination
   ``I_k = asin(-m_k . u_k / |m_k|)`` (dip below the horizon, radians) where ``u_k`` is the
   filter's current "up" direction in the sensor frame. Both are averaged over the last ``W``
   samples (trailing window; the inclination -- one ``asin`` a sample -- only where the heading
   filter reads it: band/paper, ``magdip``, the Kalman filter's dip term or the adaptive
   reference; elsewhere ``mdr_i`` is NaN). ``band`` mode: ``alpha = 1`` iff ``|mean|m| - m_ref| < T_m`` and
   ``|mean I - I_ref| < T_I``; ``paper`` mode: ``alpha = 1`` iff ``mean|m| < T_m`` and
   ``mean I < T_I``. ``use_mdr = 0`` forces ``alpha = 1`` (the detector still runs; its raw
   verdict is reported as ``disturbed``).
2. **Madgwick update** with the magnetometer term weighted by ``alpha``
   (:func:`src.pdr.madgwick.madgwick_update`); gain ``beta_init`` for the first ``n_init``
   samples (fast convergence from the e-compass start), then ``beta``.
3. **Heading** ``psi_k`` of the device forward axis (CCW from magnetic east, radians) and
   vertical specific force ``v_k = (R(q) a)_z`` (or ``|a|`` when no gyroscope is present).
4. **Yaw-variance model** (2 states: yaw error ``e``, yaw-rate bias ``b``)::

       predict:  P <- F P F^T + diag(q_g dt, q_b dt),  F = [[1, -dt], [0, 1]]
       alpha=1:  P_ee <- (1-k)^2 P_ee + (1-(1-k)^2) R_mag,  P_eb <- (1-k) P_eb,  k = dt / tau_mag

   i.e. gyro noise and bias make the yaw variance grow between magnetometer corrections; while
   the magnetometer is used, the yaw error relaxes (time constant ``tau_mag``) towards the
   magnetometer heading error ``R_mag``, so the variance is bounded by it.
5. **Step detector** on ``|a|`` smoothed by a centred sliding mean of ``N`` (odd) samples --
   the smoothed value at ``j = k - h`` (``h = (N-1)/2``) becomes known at sample ``k``. A local
   maximum ``f[j-1] < f[j] >= f[j+1]`` above ``T_peak`` becomes the *candidate* step; a later
   maximum less than ``T_time`` samples after it replaces it only if higher; the candidate is
   confirmed once ``T_time`` samples have passed without a higher maximum (and a maximum closer
   than ``T_time`` to the last confirmed step is ignored). With ``step_rel_threshold`` = rho > 0
   the threshold is ``max(T_peak, g + rho (hbar - g))`` where ``hbar`` is the running mean
   (weight 1/``step_peak_avg_steps``) of the confirmed peaks, started by the first confirmed peak
   (until then ``T_peak`` alone) and restarted after a pause of two strides. Fixed latency: a step is emitted
   exactly ``h + T_time`` samples after its peak.
6. On confirmation of step ``j``: over the samples ``(s0, j]`` with
   ``s0 = max(previous step, j - max_stride)``: Weinberg range ``d = max v~ - min v~`` of the
   smoothed vertical force, length ``L = K d^(1/4)``, heading = circular mean of ``psi`` (or
   ``psi_j``), heading variance ``P_ee`` at ``j``.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from src.pdr.fastmath import atan2 as fast_atan2, sincos_half_turn
from src.pdr.madgwick import madgwick_step_n

# ---- parameter vector layout (float64) -------------------------------------------------------
P_DT, P_BETA, P_BETA_INIT, P_NINIT, P_N, P_TPEAK, P_TTIME, P_MAXSTRIDE, P_K, P_USEMDR, P_MODE, P_W, \
    P_MREF, P_IREF, P_TM, P_TI, P_FX, P_FY, P_FZ, P_HASGYR, P_HASMAG, P_VERT, P_HAVG, P_QG, P_QB, P_KMAG, \
    P_RMAG, P_NOHEAD_VAR, P_HOLD, P_ARCH, P_QSF, P_XIO, P_MAGDIP, P_RECOVER, P_KREF, P_KOFF, P_W_QSF, P_KRATE, P_MAXRATE, P_KBIAS, P_GSTATIC, P_KF, P_KF_Q, P_KF_R0, P_KF_CM, P_KF_CI, P_KF_GATE, P_KF_CQ, P_KF_QR, P_TREL, P_KPK, P_KF_KA, P_NEEDDIP = range(53)
N_PARAMS = 53

# ---- float state layout -----------------------------------------------------------------------
S_Q0, S_Q1, S_Q2, S_Q3, S_PEE, S_PEB, S_PBB, S_SUMA, S_SUMV, S_SUMM, S_SUMI, S_CANDVAL, S_DOFF, S_MREF, \
    S_IREF, S_DRATE, S_BX, S_BY, S_BZ, S_POFF, S_P12, S_P22, S_PKAVG, S_RINN = range(24)
N_FSTATE = 24
# ---- int state layout -------------------------------------------------------------------------
I_K, I_CAND, I_LAST, I_NSTEPS, I_OKRUN, I_BADRUN, I_RS, I_MS, I_ZS = range(9)
N_ISTATE = 9

RESUM_EVERY = 4096  # running window sums are recomputed from the ring buffers this often
G_KERNEL = 9.80665  # standard gravity: the baseline of the smoothed |a| for the adaptive peak threshold


WRAP_STEP_MAX = 16.0 * math.pi  # |angle| up to which _wrap steps by whole turns (the pipeline's angles stay far below)


@nb.njit(cache=True, inline="always")
def _wrap(a):  # pragma: no cover - numba
    """Angle wrapped to (-pi, pi].

    Within ``WRAP_STEP_MAX`` (every angle of the pipeline: sums and differences of a few wrapped
    angles) by whole turns, as always; beyond it first reduced modulo 2 pi, so the loops run at most
    once more and a huge angle cannot keep them going; +-inf and NaN give NaN.
    """
    if not (-WRAP_STEP_MAX < a < WRAP_STEP_MAX):
        a = a % (2.0 * math.pi) if math.isfinite(a) else math.nan
    while a > math.pi:
        a -= 2.0 * math.pi
    while a <= -math.pi:
        a += 2.0 * math.pi
    return a


@nb.njit(cache=True, inline="always")
def _unbias(gx, gy, gz, bx, by, bz, kbias, gstatic2):  # pragma: no cover - numba
    """Gyro-bias learning and correction of one sample: ``(gx, gy, gz, bx, by, bz)`` after it."""
    if kbias > 0.0:
        # gyro bias: slow mean of the rate while the phone barely turns (standing still)
        ex, ey, ez = gx - bx, gy - by, gz - bz
        if ex * ex + ey * ey + ez * ez < gstatic2:
            bx += kbias * ex
            by += kbias * ey
            bz += kbias * ez
        gx -= bx
        gy -= by
        gz -= bz
    return gx, gy, gz, bx, by, bz


@nb.njit(cache=True, error_model="numpy")
def _confirm(j, last, prm, hist_f, hist_v, hist_c, hist_s, hist_p, H, out_idx, out_d, out_len, out_psi,
             out_var, n_out):  # pragma: no cover - numba
    """Emit step ``j`` (previous confirmed step ``last``, -1 = none) into the output arrays at
    position ``n_out``; return the new count."""
    max_stride = int(prm[P_MAXSTRIDE])
    h = (int(prm[P_N]) - 1) // 2
    s0 = j - max_stride
    if last >= 0 and last > s0:
        s0 = last
    if s0 < h - 1:
        s0 = h - 1
    vmax = -1e300
    vmin = 1e300
    c = 0.0
    s = 0.0
    Hm = H - 1  # H is a power of two
    for i in range(s0 + 1, j + 1):
        v = hist_v[i & Hm]
        if v > vmax:
            vmax = v
        if v < vmin:
            vmin = v
        c += hist_c[i & Hm]
        s += hist_s[i & Hm]
    d = vmax - vmin if vmax >= vmin else 0.0
    if d < 0.0:
        d = 0.0
    if prm[P_HAVG] > 0.0 and (c != 0.0 or s != 0.0):
        psi = math.atan2(s, c)
    else:
        psi = math.atan2(hist_s[j & Hm], hist_c[j & Hm])
    out_idx[n_out] = j
    out_d[n_out] = d
    out_len[n_out] = prm[P_K] * math.sqrt(math.sqrt(d))
    out_psi[n_out] = psi
    out_var[n_out] = hist_p[j & Hm]
    return n_out + 1


@nb.njit(cache=True, error_model="numpy", fastmath={"contract"})
def pdr_process(acc, gyr, mag, prm, st, si, ring_a, ring_v, ring_m, ring_i, ring_z, hist_f, hist_v, hist_c,
                hist_s, hist_p, o_q, o_alpha, o_dist, o_psi, o_var, o_mm, o_mi, o_doff, s_idx, s_d, s_len, s_psi,
                s_var):  # pragma: no cover - numba
    """Process one chunk of samples; returns the number of steps confirmed in this chunk.

    ``o_doff``: the magnetic offset ``d`` used at each sample (offset filters), written only when
    it has ``n`` entries (offline smoothing, :mod:`src.pdr.smooth`; pass an empty array otherwise).

    ``acc`` (n, 3) m/s^2; ``gyr``/``mag`` (n, 3) or (0, 3) when absent. Per-sample outputs
    ``o_*`` (length n) and step outputs ``s_*`` (capacity >= n // T_time + 2) are written.
    """
    n = acc.shape[0]
    dt = prm[P_DT]
    N = int(prm[P_N])
    h = (N - 1) // 2
    T = int(prm[P_TTIME])
    W = int(prm[P_W])
    H = hist_f.shape[0]
    Hm = H - 1  # power of two: i % H == i & Hm
    RM = RESUM_EVERY - 1
    has_gyr = prm[P_HASGYR] > 0.0
    has_mag = prm[P_HASMAG] > 0.0
    use_mdr = prm[P_USEMDR] > 0.0
    paper = prm[P_MODE] > 0.0
    vert_mag = prm[P_VERT] > 0.0
    fx, fy, fz = prm[P_FX], prm[P_FY], prm[P_FZ]
    kmag = prm[P_KMAG]
    one_k2 = (1.0 - kmag) * (1.0 - kmag)
    offset_arch = prm[P_ARCH] > 0.0
    thr_qsf = prm[P_QSF]
    thr_xio = prm[P_XIO]
    magdip = prm[P_MAGDIP] > 0.0
    n_recover = prm[P_RECOVER]
    kref = prm[P_KREF]
    koff = prm[P_KOFF]
    krate = prm[P_KRATE]
    maxrate = prm[P_MAXRATE]
    kbias = prm[P_KBIAS]
    use_kf = prm[P_KF] > 0.0
    kf_q = prm[P_KF_Q]
    kf_r0 = prm[P_KF_R0]
    kf_cm = prm[P_KF_CM]
    kf_ci = prm[P_KF_CI]
    kf_gate = prm[P_KF_GATE]
    kf_cq = prm[P_KF_CQ]
    kf_qr = prm[P_KF_QR]
    gstatic2 = prm[P_GSTATIC] * prm[P_GSTATIC]
    trel = prm[P_TREL]
    kpk = prm[P_KPK]
    kf_ka = prm[P_KF_KA]
    need_dip = prm[P_NEEDDIP] > 0.0
    keep_doff = o_doff.shape[0] == n and n > 0
    inv_n = 1.0 / N
    inv_w = 1.0 / W
    max_stride = int(prm[P_MAXSTRIDE])
    WQ = ring_z.shape[0]
    # the state lives in locals inside the loop (registers), written back at the end
    x_q0, x_q1, x_q2, x_q3, x_pee, x_peb, x_pbb, x_suma, x_sumv, x_summ, x_sumi, x_candval, x_doff, x_mref, x_iref, x_drate, x_bx, x_by, x_bz, x_poff, x_p12, x_p22, x_pkavg, x_rinn = (
        st[S_Q0], st[S_Q1], st[S_Q2], st[S_Q3], st[S_PEE], st[S_PEB], st[S_PBB], st[S_SUMA], st[S_SUMV], st[S_SUMM], st[S_SUMI], st[S_CANDVAL], st[S_DOFF], st[S_MREF], st[S_IREF], st[S_DRATE], st[S_BX], st[S_BY], st[S_BZ], st[S_POFF], st[S_P12], st[S_P22], st[S_PKAVG], st[S_RINN])
    n_k, n_cand, n_last, n_nsteps, n_okrun, n_badrun, n_rs, n_ms, n_zs = (
        si[I_K], si[I_CAND], si[I_LAST], si[I_NSTEPS], si[I_OKRUN], si[I_BADRUN], si[I_RS], si[I_MS], si[I_ZS])
    n_out = 0
    # Offset filters: the attitude (gyro + accelerometer only) never depends on the magnetometer,
    # so the update of sample c + 1 is started while sample c's detector, heading and steps run
    # (y_q = the quaternion after sample c): the two dependency chains overlap in the CPU, the
    # floating-point operations and their order within each chain are unchanged.
    y_q0, y_q1, y_q2, y_q3 = x_q0, x_q1, x_q2, x_q3
    y_an = 0.0  # |a| of the next sample (computed with its attitude update)
    # c = -1 (offset filters): only the attitude update of sample 0, at the same code site as every
    # other sample's (one site: the same rounding whatever the chunking, streaming = batch bit for bit)
    for c in range(-1 if (offset_arch and n > 0) else 0, n):
        k = n_k if c >= 0 else n_k - 1
        ax, ay, az = 0.0, 0.0, 0.0
        gx, gy, gz = 0.0, 0.0, 0.0
        alpha = 0.0
        disturbed = 1.0
        mx, my, mz = 0.0, 0.0, 0.0
        if c >= 0:
            ax, ay, az = acc[c, 0], acc[c, 1], acc[c, 2]
            gx, gy, gz = 0.0, 0.0, 0.0
            if has_gyr and not offset_arch:
                gx, gy, gz, x_bx, x_by, x_bz = _unbias(gyr[c, 0], gyr[c, 1], gyr[c, 2], x_bx, x_by, x_bz, kbias, gstatic2)
            # ---------------- 1. MDR detector (before the update) ----------------
            alpha = 0.0
            disturbed = 1.0
            mx, my, mz = 0.0, 0.0, 0.0
            if has_mag:
                mx, my, mz = mag[c, 0], mag[c, 1], mag[c, 2]
                qw, qx, qy, qz = x_q0, x_q1, x_q2, x_q3
                ux = 2.0 * (qx * qz - qw * qy)
                uy = 2.0 * (qw * qx + qy * qz)
                uz = 1.0 - 2.0 * (qx * qx + qy * qy)
                mn = math.sqrt(mx * mx + my * my + mz * mz)
                if need_dip and mn > 0.0:
                    sdip = -(mx * ux + my * uy + mz * uz) / mn
                    if sdip > 1.0:
                        sdip = 1.0
                    elif sdip < -1.0:
                        sdip = -1.0
                    inc = math.asin(sdip)
                else:
                    inc = 0.0
                slot = n_ms
                n_ms = 0 if slot + 1 == W else slot + 1
                if k >= W:
                    x_summ -= ring_m[slot]
                    x_sumi -= ring_i[slot]
                ring_m[slot] = mn
                ring_i[slot] = inc
                x_summ += mn
                x_sumi += inc
                cnt = W if k + 1 >= W else k + 1
                if ((k + 1) & RM) == 0:
                    sm = 0.0
                    sii = 0.0
                    for i in range(cnt):
                        sm += ring_m[i]
                        sii += ring_i[i]
                    x_summ = sm
                    x_sumi = sii
                icnt = inv_w if cnt == W else 1.0 / cnt
                mm = x_summ * icnt
                mi = x_sumi * icnt
                if offset_arch:
                    # magnetic yaw offset z = -(direction of the horizontal field in the gyro/acc frame)
                    hn = (1.0 - 2.0 * (qy * qy + qz * qz)) * mx + 2.0 * (qx * qy - qw * qz) * my + 2.0 * (qx * qz + qw * qy) * mz
                    hw = 2.0 * (qx * qy + qw * qz) * mx + (1.0 - 2.0 * (qx * qx + qz * qz)) * my + 2.0 * (qy * qz - qw * qx) * mz
                    zk = -fast_atan2(hw, hn)
                    zslot = n_zs
                    n_zs = 0 if zslot + 1 == WQ else zslot + 1
                    z_old = ring_z[zslot] if k >= WQ else zk
                    ring_z[zslot] = zk
                    if k < prm[P_NINIT]:
                        # start-up: follow the magnetometer (e-compass), reference = current field
                        x_doff = zk
                        ok = True
                    else:
                        ok = True
                        if magdip:
                            ok = abs(mm - x_mref) < prm[P_TM] and abs(mi - x_iref) < prm[P_TI]
                        if ok and thr_qsf > 0.0:
                            dz = zk - z_old
                            dz = _wrap(dz)
                            ok = abs(dz) < thr_qsf
                        if ok and thr_xio > 0.0:
                            e = zk - x_doff
                            e = _wrap(e)
                            ok = abs(e) < thr_xio
                    if ok:
                        n_okrun += 1
                        n_badrun = 0
                    else:
                        n_okrun = 0
                        n_badrun += 1
                    disturbed = 0.0 if ok else 1.0
                    alpha = 1.0 if ((ok and n_okrun > prm[P_HOLD]) or not use_mdr) else 0.0
                    if use_mdr and n_recover > 0.0 and n_badrun > n_recover:
                        # recovery trigger (x-io Fusion): rejected for too long -> trust the field again
                        x_doff = zk
                        n_badrun = 0
                        alpha = 1.0
                    d = x_doff + x_drate * dt  # the offset drifts with the estimated gyro yaw bias
                    if use_kf:
                        # Kalman filter on the offset: P grows with the gyro drift while coasting; the
                        # magnetometer's variance grows with the field's departure from the reference
                        p12 = x_p12
                        p22 = x_p22
                        poff = x_poff + kf_q * dt
                        if kf_qr > 0.0:  # second state: the offset's drift rate (gyro yaw bias)
                            poff += 2.0 * dt * p12 + dt * dt * p22
                            p12 += dt * p22
                            p22 += kf_qr * dt
                        dm = mm - x_mref
                        di = mi - x_iref
                        dq = zk - z_old  # field direction change in the gyro frame over the QSF window
                        dq = _wrap(dq)
                        if use_mdr:
                            rk = kf_r0 + kf_cm * dm * dm + kf_ci * di * di + kf_cq * dq * dq
                        else:
                            rk = kf_r0
                        e = zk - d
                        e = _wrap(e)
                        if kf_ka > 0.0 and use_mdr:
                            # adaptive base variance (per walk): the running mean of the squared
                            # innovation less the predicted offset variance, never below kf_r0
                            ra = x_rinn - poff
                            if ra > kf_r0:
                                rk += ra - kf_r0
                            if k >= prm[P_NINIT]:
                                x_rinn += kf_ka * (e * e - x_rinn)
                        # alpha = weight of this sample relative to an undisturbed one; "disturbed" when
                        # its std is more than twice the base (weight < 1/4) or it fails the gate
                        w = kf_r0 / rk
                        disturbed = 1.0 if w < 0.25 else 0.0
                        if k < prm[P_NINIT]:
                            poff = kf_r0
                            p12 = 0.0
                            p22 = (maxrate * maxrate) if kf_qr > 0.0 else 0.0
                            alpha = 1.0
                        elif not use_mdr or (alpha > 0.0 and e * e < kf_gate * (poff + rk)):
                            sk = poff + rk
                            g = poff / sk
                            d = d + g * e
                            if kf_qr > 0.0:
                                g2 = p12 / sk
                                r = x_drate + g2 * e
                                if r > maxrate:
                                    r = maxrate
                                elif r < -maxrate:
                                    r = -maxrate
                                x_drate = r
                                p22 = p22 - g2 * p12
                                p12 = (1.0 - g) * p12
                            poff = (1.0 - g) * poff
                            alpha = w
                        else:
                            alpha = 0.0
                            disturbed = 1.0
                        x_poff = poff
                        x_p12 = p12
                        x_p22 = p22
                    elif alpha > 0.0 and k >= prm[P_NINIT]:
                        e = zk - d
                        e = _wrap(e)
                        d = d + koff * e
                        r = x_drate + krate * e
                        if r > maxrate:
                            r = maxrate
                        elif r < -maxrate:
                            r = -maxrate
                        x_drate = r
                    x_doff = _wrap(d)
                    if kref > 0.0 and ok:
                        # adaptive reference: follows the field slowly while it is trusted
                        x_mref += kref * (mm - x_mref)
                        x_iref += kref * (mi - x_iref)
                else:
                    if paper:
                        ok = mm < prm[P_TM] and mi < prm[P_TI]
                    else:
                        ok = abs(mm - prm[P_MREF]) < prm[P_TM] and abs(mi - prm[P_IREF]) < prm[P_TI]
                    if ok:
                        n_okrun += 1
                    else:
                        n_okrun = 0
                    disturbed = 0.0 if ok else 1.0
                    alpha = 1.0 if ((ok and n_okrun > prm[P_HOLD]) or not use_mdr) else 0.0
                o_mm[c] = mm
                o_mi[c] = mi if need_dip else math.nan
            else:
                o_mm[c] = 0.0
                o_mi[c] = 0.0
        # ---------------- 2. orientation ----------------
        if offset_arch:
            x_q0, x_q1, x_q2, x_q3 = y_q0, y_q1, y_q2, y_q3
            anorm = y_an
            if c + 1 < n:
                gx, gy, gz = 0.0, 0.0, 0.0
                if has_gyr:
                    gx, gy, gz, x_bx, x_by, x_bz = _unbias(gyr[c + 1, 0], gyr[c + 1, 1], gyr[c + 1, 2], x_bx, x_by,
                                                           x_bz, kbias, gstatic2)
                beta = prm[P_BETA_INIT] if k + 1 < prm[P_NINIT] else prm[P_BETA]
                a0, a1, a2 = acc[c + 1, 0], acc[c + 1, 1], acc[c + 1, 2]
                an1 = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
                y_q0, y_q1, y_q2, y_q3 = madgwick_step_n(x_q0, x_q1, x_q2, x_q3, gx, gy, gz, a0, a1, a2, an1,
                                                         0.0, 0.0, 0.0, 0.0, beta, dt)
                y_an = an1
        else:
            beta = prm[P_BETA_INIT] if k < prm[P_NINIT] else prm[P_BETA]
            anorm = math.sqrt(ax * ax + ay * ay + az * az)
            x_q0, x_q1, x_q2, x_q3 = madgwick_step_n(x_q0, x_q1, x_q2, x_q3, gx, gy, gz, ax, ay, az, anorm, mx, my, mz,
                                                     alpha, beta, dt)
        qw, qx, qy, qz = x_q0, x_q1, x_q2, x_q3
        if c < 0:
            continue
        # ---------------- 3. heading and vertical force ----------------
        vn = (1.0 - 2.0 * (qy * qy + qz * qz)) * fx + 2.0 * (qx * qy - qw * qz) * fy + 2.0 * (qx * qz + qw * qy) * fz
        vw = 2.0 * (qx * qy + qw * qz) * fx + (1.0 - 2.0 * (qx * qx + qz * qz)) * fy + 2.0 * (qy * qz - qw * qx) * fz
        psi = fast_atan2(vn, -vw)
        hh = math.sqrt(vn * vn + vw * vw)
        if hh > 0.0:
            ih = 1.0 / hh
            cpsi = -vw * ih
            spsi = vn * ih
        else:
            cpsi = 1.0
            spsi = 0.0
        if offset_arch:
            # rotate by the magnetic offset d (half-angle terms also rotate the output quaternion)
            hs, hc = sincos_half_turn(0.5 * x_doff)
            cd = hc * hc - hs * hs
            sd = 2.0 * hc * hs
            cpsi, spsi = cpsi * cd - spsi * sd, spsi * cd + cpsi * sd
            psi = psi + x_doff
            if psi > math.pi:
                psi -= 2.0 * math.pi
            elif psi <= -math.pi:
                psi += 2.0 * math.pi
        if vert_mag:
            vz = anorm
        else:
            vz = 2.0 * (qx * qz - qw * qy) * ax + 2.0 * (qy * qz + qw * qx) * ay + (1.0 - 2.0 * (qx * qx + qy * qy)) * az
        # ---------------- 4. yaw variance ----------------
        if has_gyr:
            pee = x_pee
            peb = x_peb
            pbb = x_pbb
            pee = pee - 2.0 * dt * peb + dt * dt * pbb + prm[P_QG] * dt
            peb = peb - dt * pbb
            pbb = pbb + prm[P_QB] * dt
            if has_mag and alpha > 0.0:
                pee = one_k2 * pee + (1.0 - one_k2) * prm[P_RMAG]
                peb = (1.0 - kmag) * peb
            x_pee = pee
            x_peb = peb
            x_pbb = pbb
            var = x_poff if (use_kf and has_mag) else pee   # no field: the Kalman offset is never fed
        else:
            var = prm[P_NOHEAD_VAR]
        # ---------------- per-sample outputs and history ----------------
        if offset_arch:
            # rotate the gyro/acc frame about "up" by the magnetic offset: q_out = q_z(d) (x) q
            o_q[c, 0] = hc * qw - hs * qz
            o_q[c, 1] = hc * qx - hs * qy
            o_q[c, 2] = hc * qy + hs * qx
            o_q[c, 3] = hc * qz + hs * qw
        else:
            o_q[c, 0] = qw
            o_q[c, 1] = qx
            o_q[c, 2] = qy
            o_q[c, 3] = qz
        o_alpha[c] = alpha
        if keep_doff:
            o_doff[c] = x_doff
        o_dist[c] = disturbed > 0.5
        o_psi[c] = psi
        o_var[c] = var
        hslot = k & Hm
        hist_c[hslot] = cpsi
        hist_s[hslot] = spsi
        hist_p[hslot] = var
        # ---------------- 5. step detector ----------------
        rs = n_rs
        n_rs = 0 if rs + 1 == N else rs + 1
        if k >= N:
            x_suma -= ring_a[rs]
            x_sumv -= ring_v[rs]
        ring_a[rs] = anorm
        ring_v[rs] = vz
        x_suma += anorm
        x_sumv += vz
        if ((k + 1) & RM) == 0:
            sa = 0.0
            sv = 0.0
            for i in range(N if k + 1 >= N else k + 1):
                sa += ring_a[i]
                sv += ring_v[i]
            x_suma = sa
            x_sumv = sv
        if k >= N - 1:
            j = k - h  # centre of the full window: its smoothed value is now known
            hist_f[j & Hm] = x_suma * inv_n
            hist_v[j & Hm] = x_sumv * inv_n
            jm = j - 1  # can we decide whether j-1 is a local maximum?
            thr = prm[P_TPEAK]
            if trel > 0.0:
                # adaptive threshold: a peak must also rise trel of the way from gravity to the mean
                # height of the recent steps (secondary heel-strike / push-off peaks do not); the
                # mean forgets after a pause of two strides (a new, softer walk starts afresh)
                if n_cand < 0 and n_last >= 0 and jm - n_last > 2 * max_stride:
                    x_pkavg = -1.0  # no recent steps: the next confirmed peak starts the mean
                if x_pkavg > 0.0:
                    t2 = G_KERNEL + trel * (x_pkavg - G_KERNEL)
                    if t2 > thr:
                        thr = t2
            if jm - 1 >= h:
                f0 = hist_f[(jm - 1) & Hm]
                f1 = hist_f[jm & Hm]
                f2 = hist_f[j & Hm]
                if f1 > f0 and f1 >= f2 and f1 > thr:
                    cand = n_cand
                    last = n_last
                    if cand < 0:
                        if last < 0 or jm - last >= T:
                            n_cand = jm
                            x_candval = f1
                    elif jm - cand < T:
                        if f1 > x_candval:
                            n_cand = jm
                            x_candval = f1
                    else:
                        if x_pkavg < 0.0:
                            x_pkavg = x_candval
                        else:
                            x_pkavg += kpk * (x_candval - x_pkavg)
                        n_out = _confirm(cand, n_last, prm, hist_f, hist_v, hist_c, hist_s, hist_p, H, s_idx, s_d, s_len,
                                         s_psi, s_var, n_out)
                        n_last = cand
                        n_nsteps += 1
                        n_cand = jm
                        x_candval = f1
            cand = n_cand
            if cand >= 0 and jm >= cand + T - 1:
                if x_pkavg < 0.0:
                    x_pkavg = x_candval
                else:
                    x_pkavg += kpk * (x_candval - x_pkavg)
                n_out = _confirm(cand, n_last, prm, hist_f, hist_v, hist_c, hist_s, hist_p, H, s_idx, s_d, s_len, s_psi,
                                 s_var, n_out)
                n_last = cand
                n_nsteps += 1
                n_cand = -1
        n_k = k + 1
    st[S_Q0] = x_q0
    st[S_Q1] = x_q1
    st[S_Q2] = x_q2
    st[S_Q3] = x_q3
    st[S_PEE] = x_pee
    st[S_PEB] = x_peb
    st[S_PBB] = x_pbb
    st[S_SUMA] = x_suma
    st[S_SUMV] = x_sumv
    st[S_SUMM] = x_summ
    st[S_SUMI] = x_sumi
    st[S_CANDVAL] = x_candval
    st[S_DOFF] = x_doff
    st[S_MREF] = x_mref
    st[S_IREF] = x_iref
    st[S_DRATE] = x_drate
    st[S_BX] = x_bx
    st[S_BY] = x_by
    st[S_BZ] = x_bz
    st[S_POFF] = x_poff
    st[S_P12] = x_p12
    st[S_P22] = x_p22
    st[S_PKAVG] = x_pkavg
    st[S_RINN] = x_rinn
    si[I_K] = n_k
    si[I_CAND] = n_cand
    si[I_LAST] = n_last
    si[I_NSTEPS] = n_nsteps
    si[I_OKRUN] = n_okrun
    si[I_BADRUN] = n_badrun
    si[I_RS] = n_rs
    si[I_MS] = n_ms
    si[I_ZS] = n_zs
    return n_out


@nb.njit(cache=True, error_model="numpy")
def pdr_flush(prm, st, si, hist_f, hist_v, hist_c, hist_s, hist_p, s_idx, s_d, s_len, s_psi, s_var):  # pragma: no cover
    """Confirm a pending candidate at the end of the data; returns 0 or 1 steps."""
    cand = si[I_CAND]
    if cand < 0:
        return 0
    H = hist_f.shape[0]
    n = _confirm(cand, si[I_LAST], prm, hist_f, hist_v, hist_c, hist_s, hist_p, H, s_idx, s_d, s_len, s_psi, s_var, 0)
    si[I_LAST] = cand
    si[I_NSTEPS] += 1
    si[I_CAND] = -1
    return n


@nb.njit(cache=True, error_model="numpy")
def integrate_steps(length, psi_raw, offset, x0, y0, psi_out, xy_out):  # pragma: no cover - numba
    """``psi = wrap(psi_raw + offset)``; ``xy[i+1] = xy[i] + L_i [cos psi_i, sin psi_i]`` from (x0, y0).

    ``xy_out`` has ``len(length) + 1`` rows; row 0 is the start.
    """
    x = x0
    y = y0
    xy_out[0, 0] = x
    xy_out[0, 1] = y
    for i in range(length.shape[0]):
        p = psi_raw[i] + offset
        p = _wrap(p)
        psi_out[i] = p
        x = x + length[i] * math.cos(p)
        y = y + length[i] * math.sin(p)
        xy_out[i + 1, 0] = x
        xy_out[i + 1, 1] = y


@nb.njit(cache=True, error_model="numpy")
def offset_wrapped(psi_raw, offset, out):  # pragma: no cover - numba
    """``out = wrap(psi_raw + offset)`` to (-pi, pi] (per-sample headings; no trig)."""
    for i in range(psi_raw.shape[0]):
        out[i] = _wrap(psi_raw[i] + offset)


def history_size(n_window: int, t_time: int, max_stride: int) -> int:
    """Ring-buffer length able to hold a whole step segment plus the detector latency."""
    need = max_stride + t_time + n_window + 8
    size = 64
    while size < need:
        size *= 2
    return size


def new_state(prm: np.ndarray, q0: np.ndarray, p0: tuple[float, float, float],
              ref: tuple[float, float] = (0.0, 0.0)) -> dict[str, np.ndarray]:
    """Fresh state arrays for :func:`pdr_process` (all float64 except ``si``)."""
    N = int(prm[P_N])
    W = int(prm[P_W])
    WQ = max(1, int(prm[P_W_QSF]))
    H = history_size(N, int(prm[P_TTIME]), int(prm[P_MAXSTRIDE]))
    st = np.zeros(N_FSTATE)
    st[0:4] = q0
    st[S_PEE], st[S_PEB], st[S_PBB] = p0
    st[S_MREF], st[S_IREF] = ref
    st[S_PKAVG] = -1.0
    st[S_RINN] = prm[P_KF_R0]
    si = np.zeros(N_ISTATE, dtype=np.int64)
    si[I_CAND] = -1
    si[I_LAST] = -1
    return {
        "st": st, "si": si,
        "ring_a": np.zeros(N), "ring_v": np.zeros(N), "ring_m": np.zeros(W), "ring_i": np.zeros(W),
        "ring_z": np.zeros(WQ),
        "hist_f": np.zeros(H), "hist_v": np.zeros(H), "hist_c": np.zeros(H), "hist_s": np.zeros(H),
        "hist_p": np.zeros(H),
    }
