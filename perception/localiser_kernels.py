"""The self-localiser's hot loops, compiled with numba: the pose tracker's Gauss-Newton update and the particles'
line-point likelihood. ``perception.self_localiser`` prepares the arrays and calls these; the arithmetic is the
one its docstring describes.

Compiled on first use and cached next to this file (or in numba's user cache, or ``NUMBA_CACHE_DIR``, where
that is read-only): the first process after an install pays the compilation (about 6 s on the development
machine), later ones about 0.1 s to load. ``warm_up`` does that before the first frame (``SelfLocaliser``
calls it), so that no frame of a trial waits for the compiler.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def _solve_spd(H: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with H x = b for a symmetric positive-definite H (n, n) by Cholesky; b (n,) or (n, m)."""
    n = H.shape[0]
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = math.sqrt(s) if s > 0.0 else 1e-300
            else:
                L[i, j] = s / L[j, j]
    x = b.copy()
    for i in range(n):
        for k in range(i):
            x[i] -= L[i, k] * x[k]
        x[i] /= L[i, i]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            x[i] -= L[k, i] * x[k]
        x[i] /= L[i, i]
    return x


@_jit
def _inv3(m):
    """Inverse of a symmetric 3x3 matrix by cofactors (as ``np.linalg.inv`` up to rounding)."""
    a, b, c = m[0, 0], m[0, 1], m[0, 2]
    d, e, f = m[1, 1], m[1, 2], m[2, 2]
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * A + b * B + c * C
    out = np.empty((3, 3))
    out[0, 0], out[0, 1], out[0, 2] = A / det, B / det, C / det
    out[1, 0], out[1, 1], out[1, 2] = B / det, D / det, E / det
    out[2, 0], out[2, 1], out[2, 2] = C / det, E / det, F / det
    return out


@_jit
def _goal_inverses(goal_cov, goal_k, goal_floor2):
    """Per goal reading and post (A, 2, 3): the inverse of the post's covariance plus ``goal_floor2`` on the
    diagonal, as its (0, 0), (0, 1) = (1, 0) and (1, 1) entries."""
    out = np.zeros((goal_cov.shape[0], 2, 3))
    for i in range(goal_cov.shape[0]):
        for j in range(goal_k[i]):
            a = goal_cov[i, j, 0, 0] + goal_floor2
            b = goal_cov[i, j, 0, 1]
            d = goal_cov[i, j, 1, 1] + goal_floor2
            det = a * d - b * b
            out[i, j, 0], out[i, j, 1], out[i, j, 2] = d / det, -b / det, a / det
    return out


@_jit
def gauss_newton(mu0, P0, pitch_info, use_pitch, pts, cov, floor2, scale, camera_height, lo, cell, nx_grid, ny_grid, line,
                 huber, iterations, goal_xy, goal_cov, goal_which, goal_k, goal_start, posts, goal_floor2):
    """The pose tracker's update (``SelfLocaliser._update``): Gauss-Newton on (x, y, theta, pitch error) from the
    prior ``mu0`` (3,) with covariance ``P0`` (3, 3) and the pitch error's prior information ``pitch_info``
    (1 / rad^2; used only with ``use_pitch``, else the pitch error stays 0), the line points ``pts`` (M, 2) with covariances
    ``cov`` (M, 2, 2) against the grid's nearest lines ``line`` (nx * ny, 3), and the goal readings: reading i
    has ``goal_k[i]`` posts (indices ``goal_which[i]`` into a goal's (left, right)) at ``goal_xy[i]`` (2, 2)
    with covariances ``goal_cov[i]`` (2, 2, 2); readings ``goal_start[r]:goal_start[r + 1]`` are one goal
    measurement's, which is matched to the best of the field's goals ``posts`` (G, 2, 2) and readings.

    Returns the pose (3,), its covariance (3, 3) from the information at the last iterate, whether a two-post
    goal was rejected by the chi-square gate in the last iteration, and whether pose and covariance are finite."""
    info0 = np.zeros((4, 4))
    info0[:3, :3] = _inv3(P0)
    info0[3, 3] = pitch_info if use_pitch else 1.0
    m = pts.shape[0]
    h = camera_height
    vx = np.zeros(m)
    vy = np.zeros(m)
    if use_pitch:
        for i in range(m):
            d = math.hypot(pts[i, 0], pts[i, 1])
            k = (d * d + h * h) / (h * max(d, 1e-6))
            vx[i] = pts[i, 0] * k
            vy[i] = pts[i, 1] * k
    var_c = np.empty((m, 3))
    for i in range(m):
        var_c[i, 0] = cov[i, 0, 0]
        var_c[i, 1] = cov[i, 0, 1]
        var_c[i, 2] = cov[i, 1, 1]
    n_read = goal_xy.shape[0]
    sinv = _goal_inverses(goal_cov, goal_k, goal_floor2)
    gv = np.zeros((n_read, 2, 2))
    for i in range(n_read):
        for j in range(goal_k[i]):
            if use_pitch:
                dp = math.hypot(goal_xy[i, j, 0], goal_xy[i, j, 1])
                k = (dp * dp + h * h) / (h * max(dp, 1e-6))
                gv[i, j, 0] = goal_xy[i, j, 0] * k
                gv[i, j, 1] = goal_xy[i, j, 1] * k
    n_goals = goal_start.shape[0] - 1
    n_posts = posts.shape[0]
    mu = np.zeros(4)
    mu[:3] = mu0
    H = info0.copy()
    g = np.zeros(4)
    J = np.zeros(4)
    Jg = np.zeros((2, 4))
    e = np.zeros((2, 2))
    best_e = np.zeros((2, 2))
    rejected = False
    for _ in range(iterations):
        rejected = False
        cs, sn = math.cos(mu[2]), math.sin(mu[2])
        e_p = mu[3]
        dth = mu[2] - mu0[2]
        d0 = np.array([mu[0] - mu0[0], mu[1] - mu0[1], math.atan2(math.sin(dth), math.cos(dth)), e_p])
        H[:, :] = info0
        for a in range(4):
            s = 0.0
            for b in range(4):
                s += info0[a, b] * d0[b]
            g[a] = s
        for i in range(m):
            qpx = pts[i, 0] + e_p * vx[i]
            qpy = pts[i, 1] + e_p * vy[i]
            qx = mu[0] + cs * qpx - sn * qpy
            qy = mu[1] + sn * qpx + cs * qpy
            ix = min(max(int((qx - lo[0]) / cell), 0), nx_grid - 1)
            iy = min(max(int((qy - lo[1]) / cell), 0), ny_grid - 1)
            c = ix * ny_grid + iy
            nx = np.float64(line[c, 0])
            ny = np.float64(line[c, 1])
            r = nx * qx + ny * qy - np.float64(line[c, 2])
            rx = cs * nx + sn * ny
            ry = -sn * nx + cs * ny
            var = rx * rx * var_c[i, 0] + 2.0 * rx * ry * var_c[i, 1] + ry * ry * var_c[i, 2] + floor2
            z = abs(r) / math.sqrt(var)
            if z > 4.0 * huber:
                continue
            wgt = (1.0 if z <= huber else huber / max(z, 1e-12)) / var * scale
            J[0] = nx
            J[1] = ny
            J[2] = nx * (-sn * qpx - cs * qpy) + ny * (cs * qpx - sn * qpy)
            J[3] = rx * vx[i] + ry * vy[i]
            for a in range(4):
                ja = J[a] * wgt
                g[a] += ja * r
                for b in range(4):
                    H[a, b] += ja * J[b]
        for gi in range(n_goals):
            best_chi = np.inf
            best_i = -1
            best_p = -1
            for i in range(goal_start[gi], goal_start[gi + 1]):
                for pi in range(n_posts):
                    chi = 0.0
                    for j in range(goal_k[i]):
                        post = posts[pi, goal_which[i, j]]
                        ex, ey = post[0] - mu[0], post[1] - mu[1]
                        e0 = cs * ex + sn * ey - (goal_xy[i, j, 0] + e_p * gv[i, j, 0])
                        e1 = -sn * ex + cs * ey - (goal_xy[i, j, 1] + e_p * gv[i, j, 1])
                        e[j, 0] = e0
                        e[j, 1] = e1
                        chi += (e0 * (sinv[i, j, 0] * e0 + sinv[i, j, 1] * e1)
                                + e1 * (sinv[i, j, 1] * e0 + sinv[i, j, 2] * e1))
                    if chi < best_chi:
                        best_chi, best_i, best_p = chi, i, pi
                        best_e[:, :] = e
            if best_i < 0:
                continue
            k_posts = goal_k[best_i]
            if best_chi > 9.0 * k_posts:
                rejected = rejected or k_posts == 2
                continue
            for j in range(k_posts):
                post = posts[best_p, goal_which[best_i, j]]
                ex, ey = post[0] - mu[0], post[1] - mu[1]
                Jg[0, 0], Jg[0, 1], Jg[0, 2], Jg[0, 3] = -cs, -sn, -sn * ex + cs * ey, -gv[best_i, j, 0]
                Jg[1, 0], Jg[1, 1], Jg[1, 2], Jg[1, 3] = sn, -cs, -cs * ex - sn * ey, -gv[best_i, j, 1]
                s00, s01, s11 = sinv[best_i, j, 0], sinv[best_i, j, 1], sinv[best_i, j, 2]
                for a in range(4):
                    js0 = Jg[0, a] * s00 + Jg[1, a] * s01
                    js1 = Jg[0, a] * s01 + Jg[1, a] * s11
                    g[a] += js0 * best_e[j, 0] + js1 * best_e[j, 1]
                    for b in range(4):
                        H[a, b] += js0 * Jg[0, b] + js1 * Jg[1, b]
        step = _solve_spd(H, g)
        for a in range(4):
            mu[a] -= step[a]
        mu[2] = math.atan2(math.sin(mu[2]), math.cos(mu[2]))
        if abs(step[0]) + abs(step[1]) < 1e-3 and abs(step[2]) < 1e-3:
            break
    inv = _solve_spd(H, np.eye(4))
    P = np.empty((3, 3))
    finite = True
    for a in range(3):
        finite = finite and math.isfinite(mu[a])
        for b in range(3):
            P[a, b] = 0.5 * (inv[a, b] + inv[b, a])
            finite = finite and math.isfinite(P[a, b])
    return mu[:3].copy(), P, rejected, finite


@_jit
def predict_pose(mu, cov, dx, dy, dth, s_xy, s_th):
    """The pose tracker's prediction: pose ``mu`` (3,) moved by the odometry (dx, dy in the robot frame, dth),
    covariance ``cov`` (3, 3) carried by the motion's Jacobian, plus ``s_xy`` (m) per axis and ``s_th`` (rad)
    of motion noise."""
    cs, sn = math.cos(mu[2]), math.sin(mu[2])
    F = np.eye(3)
    F[0, 2] = -sn * dx - cs * dy
    F[1, 2] = cs * dx - sn * dy
    th = mu[2] + dth
    out = np.array([mu[0] + cs * dx - sn * dy, mu[1] + sn * dx + cs * dy, math.atan2(math.sin(th), math.cos(th))])
    FC = np.zeros((3, 3))  # no BLAS in numba without scipy: the products by hand
    for a in range(3):
        for b in range(3):
            for k in range(3):
                FC[a, b] += F[a, k] * cov[k, b]
    P = np.zeros((3, 3))
    for a in range(3):
        for b in range(3):
            for k in range(3):
                P[a, b] += FC[a, k] * F[b, k]
    P[0, 0] += s_xy * s_xy
    P[1, 1] += s_xy * s_xy
    P[2, 2] += s_th * s_th
    return out, P


@_jit
def reweight(w, log_likelihood, log_sum, n_obs):
    """The particles' new weights (normalised) from their weights ``w`` and the frame's ``log_likelihood``,
    the frame's quality for augmented MCL (the mean per-observation likelihood, ``exp(log_sum / n_obs)``,
    averaged over the old weights; 1 without observations) and the new weights' effective sample size."""
    n = w.shape[0]
    lw = np.empty(n)
    top = -np.inf
    for i in range(n):
        lw[i] = math.log(max(w[i], 1e-300)) + log_likelihood[i]
        top = max(top, lw[i])
    total = 0.0
    quality = 0.0
    for i in range(n):
        lw[i] = math.exp(lw[i] - top)
        total += lw[i]
        quality += w[i] * (math.exp(log_sum[i] / n_obs) if n_obs else 1.0)
    sq = 0.0
    for i in range(n):
        lw[i] /= total
        sq += lw[i] * lw[i]
    return lw, quality, 1.0 / sq


@_jit
def systematic_pick(w, u0, n):
    """Low-variance (systematic) resampling: the indices of ``n`` draws from the weights ``w`` (summing to 1)
    at the points ``(u0 + k) / n``, as ``np.searchsorted(np.cumsum(w), (u0 + np.arange(n)) / n)`` with the
    last cumulative weight set to 1."""
    m = w.shape[0]
    cum = np.empty(m)
    acc = 0.0
    for i in range(m):
        acc += w[i]
        cum[i] = acc
    cum[m - 1] = 1.0
    out = np.empty(n, dtype=np.int64)
    j = 0
    for k in range(n):
        u = (u0 + k) / n
        while j < m and cum[j] < u:
            j += 1
        out[k] = j
    return out


@_jit
def anchor_odds(p, anchors, weights, s2):
    """Log-odds (N,) of the poses ``p`` (N, 3) against their mirror images (turned 180 degrees about the
    centre mark) from Gaussian bumps of variance ``s2 / 2`` (m^2) at the ``anchors`` (K, 2+) with ``weights``
    (K,), clipped to +-30."""
    out = np.empty(p.shape[0])
    for i in range(p.shape[0]):
        direct = 0.0
        flipped = 0.0
        for k in range(anchors.shape[0]):
            dx, dy = p[i, 0] - anchors[k, 0], p[i, 1] - anchors[k, 1]
            mx, my = -p[i, 0] - anchors[k, 0], -p[i, 1] - anchors[k, 1]
            direct += weights[k] * math.exp(-(dx * dx + dy * dy) / s2)
            flipped += weights[k] * math.exp(-(mx * mx + my * my) / s2)
        out[i] = min(max(math.log(direct + 1e-300) - math.log(flipped + 1e-300), -30.0), 30.0)
    return out


@_jit
def move_particles(p, rng, dx, dy, dth, s_xy, s_th):
    """The particles ``p`` (N, 3) moved in place by the odometry (dx, dy in each particle's frame, dth) with
    standard normal noise scaled by ``s_xy`` (m, per axis) and ``s_th`` (rad), drawn from the numpy Generator
    ``rng``: the same draws, in the same order, as ``rng.standard_normal((N, 3))``."""
    two_pi = 2.0 * math.pi
    noise = rng.standard_normal((p.shape[0], 3))
    for i in range(p.shape[0]):
        ddx = dx + s_xy * noise[i, 0]
        ddy = dy + s_xy * noise[i, 1]
        cs, sn = math.cos(p[i, 2]), math.sin(p[i, 2])
        p[i, 0] += cs * ddx - sn * ddy
        p[i, 1] += sn * ddx + cs * ddy
        a = p[i, 2] + dth + s_th * noise[i, 2] + math.pi
        p[i, 2] = (a if 0.0 <= a < two_pi else a % two_pi) - math.pi  # the same as a % two_pi - pi


@_jit
def cholesky3(P, jitter):
    """Lower Cholesky factor of the symmetric 3x3 ``P + jitter I`` (zero columns where it is not positive)."""
    A = P + np.eye(3) * jitter
    L = np.zeros((3, 3))
    for i in range(3):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = math.sqrt(s) if s > 0.0 else 0.0
            elif L[j, j] > 0.0:
                L[i, j] = s / L[j, j]
    return L


@_jit
def log_likelihood(p, pts, cov, floor2, line_scale, lo, cell, nx_grid, ny_grid, dist, lut, lut_scale, goal_xy, goal_cov,
                   goal_which, goal_k, goal_start, posts, goal_floor2, goal_outlier, wall_lo, wall_hi, log_outside):
    """Per particle of ``p`` (N, 3): the frame's log-likelihood and the sum of its per-observation
    log-likelihoods (``SelfLocaliser._log_likelihood``).

    Line points ``pts`` (M, 2) with covariances ``cov`` (M, 2, 2): log((1 - eps) exp(-d^2 / 2 s^2) + eps)
    (tabulated in ``lut`` per ``1 / lut_scale`` of the exponent; d from the distance grid, s^2 the larger
    eigenvalue of the covariance plus ``floor2``), summed and scaled by ``line_scale`` in the
    log-likelihood. Goal measurements (as in ``gauss_newton``): the best association of each with the field's
    goals ``posts`` and its readings, Gaussian with the readings' covariances plus ``goal_floor2``, mixed with
    ``goal_outlier``. A particle outside the walls (``wall_lo``, ``wall_hi``) gets ``log_outside``."""
    n, m = p.shape[0], pts.shape[0]
    total = np.zeros(n)
    log_sum = np.zeros(n)
    inv2s2 = np.empty(m)
    px = np.empty(m)
    py = np.empty(m)
    for j in range(m):
        a, b, d = cov[j, 0, 0], cov[j, 0, 1], cov[j, 1, 1]
        inv2s2[j] = 0.5 / (0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b) + floor2)
        px[j] = pts[j, 0]
        py[j] = pts[j, 1]
    top = lut.shape[0] - 1
    inv_cell = 1.0 / cell
    sinv = _goal_inverses(goal_cov, goal_k, goal_floor2)
    n_goals = goal_start.shape[0] - 1
    log_keep = math.log(1.0 - goal_outlier)
    idx = np.empty(m, dtype=np.int64)
    for i in range(n):
        x, y = p[i, 0], p[i, 1]
        cs, sn = math.cos(p[i, 2]), math.sin(p[i, 2])
        if m:
            cg, sg = cs * inv_cell, sn * inv_cell
            ox, oy = (x - lo[0]) * inv_cell, (y - lo[1]) * inv_cell
            # Three passes (grid cells, table entries, the sum in order): the first two vectorise, and the sum
            # is the same as one pass's.
            for j in range(m):
                ix = min(max(int(ox + cg * px[j] - sg * py[j]), 0), nx_grid - 1)
                iy = min(max(int(oy + sg * px[j] + cg * py[j]), 0), ny_grid - 1)
                idx[j] = ix * ny_grid + iy
            for j in range(m):
                dd = np.float64(dist[idx[j]])
                idx[j] = min(int(dd * dd * inv2s2[j] * lut_scale), top)
            s = 0.0
            for j in range(m):
                s += lut[idx[j]]
            log_sum[i] = s
            total[i] = s * line_scale
        for gi in range(n_goals):
            best = -np.inf
            for r in range(goal_start[gi], goal_start[gi + 1]):
                for pi in range(posts.shape[0]):
                    ll = 0.0
                    for j in range(goal_k[r]):
                        post = posts[pi, goal_which[r, j]]
                        ex, ey = post[0] - x, post[1] - y
                        rx = cs * ex + sn * ey - goal_xy[r, j, 0]
                        ry = -sn * ex + cs * ey - goal_xy[r, j, 1]
                        ll -= 0.5 * (sinv[r, j, 0] * rx * rx + 2.0 * sinv[r, j, 1] * rx * ry + sinv[r, j, 2] * ry * ry)
                    best = max(best, ll)
            # log((1 - eps) exp(best) + eps), without underflow far from the goal
            hi = max(best + log_keep, math.log(goal_outlier))
            lo_ = min(best + log_keep, math.log(goal_outlier))
            gl = hi + math.log1p(math.exp(lo_ - hi))
            total[i] += gl
            log_sum[i] += gl
        if x < wall_lo[0] or x > wall_hi[0] or y < wall_lo[1] or y > wall_hi[1]:
            total[i] += log_outside
    return total, log_sum


@_jit
def _mean_of(idx, m, px, py, cth, sth, w, sign, tot):
    """Weighted mean pose of the particles ``idx[:m]`` (in that order; ``sign`` -1: the particle's mirror
    image), their weights summing to ``tot``."""
    sx = sy = ss = sc = 0.0
    for j in range(m):
        i = idx[j]
        ws = w[i] * sign[i]
        sx += ws * px[i]
        sy += ws * py[i]
        ss += ws * sth[i]
        sc += ws * cth[i]
    return np.array([sx / tot, sy / tot, math.atan2(ss, sc)])


@_jit
def clusters(p, w, lam, radius, heading, max_hypotheses, min_weight, symmetric):
    """The particle clusters of ``SelfLocaliser._clusters``: particles ``p`` (N, 3) with weights ``w`` (N,) and
    mirror log-odds ``lam`` (N,; NaN: undecided; filled in place) grouped around the heaviest cell of a
    (``radius``, ``radius``, ``heading``) grid, up to ``max_hypotheses`` clusters of at least ``min_weight``;
    on a ``symmetric`` field a particle near a cluster's mirror image joins it mirrored.

    Returns (K, shares (H,), means (H, 3), covariances (H, 3, 3), weight share on the mean rather than its
    mirror image (H,), members (H, N) and mirrored members (H, N)); the first K rows are the clusters."""
    n = p.shape[0]
    h_max = max_hypotheses
    shares = np.zeros(h_max)
    means = np.zeros((h_max, 3))
    covs = np.zeros((h_max, 3, 3))
    on_means = np.zeros(h_max)
    members = np.zeros((h_max, n), dtype=np.bool_)
    flips = np.zeros((h_max, n), dtype=np.bool_)
    if n == 0:
        return 0, shares, means, covs, on_means, members, flips
    two_pi = 2.0 * math.pi
    nb_th = max(1, int(round(two_pi / heading)))
    px, py, pth = p[:, 0], p[:, 1], p[:, 2]
    # cos and sin of a particle's heading are computed when first needed: a particle far from every
    # cluster's mean never needs them
    cth = np.empty(n)
    sth = np.empty(n)
    trig = np.zeros(n, dtype=np.bool_)
    bx = np.empty(n, dtype=np.int64)
    by = np.empty(n, dtype=np.int64)
    bt = np.empty(n, dtype=np.int64)
    for i in range(n):
        bx[i] = int(math.floor(px[i] / radius))
        by[i] = int(math.floor(py[i] / radius))
        bt[i] = int(math.floor((pth[i] + math.pi) / two_pi * nb_th)) % nb_th
    bx -= bx.min()
    by -= by.min()
    ny = by.max() + 1
    key = (bx * ny + by) * nb_th + bt
    sums = np.zeros(key.max() + 1)
    r2 = radius * radius
    cos_h = math.cos(heading)
    # The free particles as an ascending index list that shrinks cluster by cluster; every sum below runs
    # over the same particles in the same order as a pass over all of them that adds zeros would.
    free_idx = np.arange(n)
    nf = n
    cell = np.empty(n, dtype=np.int64)
    mem = np.empty(n, dtype=np.int64)
    sign = np.ones(n)
    k = 0
    while k < h_max:
        if nf == 0:
            break
        for j in range(nf):
            sums[key[free_idx[j]]] = 0.0
        for j in range(nf):
            i = free_idx[j]
            sums[key[i]] += w[i]
        # the heaviest cell (the lowest key of equally heavy ones, as np.argmax over all cells)
        top = -1
        best = -np.inf
        for j in range(nf):
            kk = key[free_idx[j]]
            v = sums[kk]
            if v > best or (v == best and kk < top):
                best, top = v, kk
        n_cell = 0
        tot = 0.0
        for j in range(nf):
            i = free_idx[j]
            if key[i] == top:
                if not trig[i]:
                    cth[i], sth[i], trig[i] = math.cos(pth[i]), math.sin(pth[i]), True
                cell[n_cell] = i
                n_cell += 1
                tot += w[i]
        mean = _mean_of(cell, n_cell, px, py, cth, sth, w, sign, tot)  # a free particle's sign is 1
        cm, sm = math.cos(mean[2]), math.sin(mean[2])
        n_member = 0
        for j in range(nf):
            i = free_idx[j]
            dx, dy = px[i] - mean[0], py[i] - mean[1]
            near = dx * dx + dy * dy <= r2
            mx, my = px[i] + mean[0], py[i] + mean[1]  # the mirror image's offset, negated
            near_mirror = symmetric and mx * mx + my * my <= r2
            if not (near or near_mirror):
                continue
            if not trig[i]:
                cth[i], sth[i], trig[i] = math.cos(pth[i]), math.sin(pth[i]), True
            along = cth[i] * cm + sth[i] * sm
            if near and along >= cos_h:
                members[k, i] = True
                sign[i] = 1.0
                mem[n_member] = i
                n_member += 1
            elif near_mirror and -along >= cos_h:
                members[k, i] = flips[k, i] = True
                sign[i] = -1.0
                mem[n_member] = i
                n_member += 1
        if n_member == 0:
            for j in range(n_cell):
                i = cell[j]
                members[k, i] = True
                sign[i] = 1.0
                mem[j] = i
            n_member = n_cell
        share = 0.0
        for j in range(n_member):
            share += w[mem[j]]
        if share < min_weight:
            members[k, :] = False
            flips[k, :] = False
            break
        mean = _mean_of(mem, n_member, px, py, cth, sth, w, sign, share)
        cov = np.zeros((3, 3))
        w_known = 0.0
        s_known = 0.0
        n_known = 0
        r = np.zeros(3)
        for j in range(n_member):
            i = mem[j]
            sg = sign[i]
            r[0] = px[i] * sg - mean[0]
            r[1] = py[i] * sg - mean[1]
            a = pth[i] + (math.pi if sg < 0 else 0.0) - mean[2] + math.pi
            r[2] = (a if 0.0 <= a < two_pi else a % two_pi) - math.pi  # the same as a % two_pi - pi
            wi = w[i] / share
            for a_ in range(3):
                for b_ in range(3):
                    cov[a_, b_] += r[a_] * wi * r[b_]
            if symmetric:
                lm = lam[i] * sg
                if math.isfinite(lm):
                    n_known += 1
                    w_known += wi
                    s_known += wi * 0.5 * (1.0 + math.tanh(0.5 * lm))
        for a_ in range(3):
            cov[a_, a_] += 1e-6
        on_mean = 1.0
        if symmetric:
            on_mean = s_known / w_known if n_known > 0 else 0.5
            q = min(max(on_mean, 1e-9), 1.0 - 1e-9)
            fill = math.log(q / (1.0 - q))
            for j in range(n_member):
                i = mem[j]
                if not math.isfinite(lam[i] * sign[i]):
                    lam[i] = fill * sign[i]
        shares[k] = share
        means[k] = mean
        covs[k] = cov
        on_means[k] = on_mean
        m = 0
        for j in range(nf):
            i = free_idx[j]
            if not members[k, i]:
                free_idx[m] = i
                m += 1
        nf = m
        k += 1
    if symmetric:
        for i in range(n):
            if not math.isfinite(lam[i]):
                lam[i] = 0.0
    return k, shares, means, covs, on_means, members, flips


_warm = False


def warm_up() -> None:
    """Compile (or load from the cache) every kernel for the argument types the self-localiser passes, once
    per process."""
    global _warm
    if _warm:
        return
    i8 = np.int64
    p = np.zeros((2, 3))
    pts = np.array([[1.0, 0.1], [1.5, -0.2]])
    cov = np.stack([np.eye(2) * 1e-4] * 2)
    goals = (np.ones((1, 2, 2)), np.stack([np.stack([np.eye(2) * 1e-3] * 2)]), np.array([[0, 1]], dtype=i8),
             np.array([2], dtype=i8), np.array([0, 1], dtype=i8))
    posts = np.array([[[2.0, 0.5], [2.0, -0.5]]])
    lo, hi = np.array([-3.0, -3.0]), np.array([3.0, 3.0])
    grid = np.zeros(16, dtype=np.float32)
    line = np.tile(np.array([1.0, 0.0, 0.0], dtype=np.float32), (16, 1))
    lut = np.zeros(8, dtype=np.float32)
    gauss_newton(np.zeros(3), np.eye(3), 1.0, True, pts, cov, 1e-4, 1.0, 0.17, lo, 1.5, 4, 4, line, 2.0, 2, *goals,
                 posts, 1e-3)
    total, log_sum = log_likelihood(p, pts, cov, 1e-3, 1.0, lo, 1.5, 4, 4, grid, lut, 100.0, *goals, posts, 1e-3,
                                    0.05, lo, hi, -6.9)
    reweight(np.full(2, 0.5), total, log_sum, 3)
    systematic_pick(np.full(2, 0.5), 0.5, 2)
    clusters(p, np.full(2, 0.5), np.zeros(2), 0.5, 0.6, 4, 0.02, True)
    move_particles(p, np.random.default_rng(0), 0.0, 0.0, 0.0, 0.01, 0.01)
    anchor_odds(p, np.zeros((1, 2)), np.ones(1), 8.0)
    predict_pose(np.zeros(3), np.eye(3), 0.0, 0.0, 0.0, 0.01, 0.01)
    cholesky3(np.eye(3), 1e-8)
    _warm = True


__all__ = ["warm_up", "anchor_odds", "cholesky3", "clusters", "gauss_newton", "log_likelihood", "move_particles", "predict_pose",
           "reweight", "systematic_pick"]
