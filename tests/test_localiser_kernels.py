"""The self-localiser's compiled kernels (perception.localiser_kernels) against plain numpy versions of the same
arithmetic (the localiser's code before it was compiled), on synthetic frames and particle sets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception import localiser_kernels as kernels
from perception.field import get_field
from perception.landmark_synth import LandmarkSynth
from perception.self_localiser import (LocaliserConfig, PosePrior, SelfLocaliser, _field_model, _Frame,
                                       _goal_readings, _pack_goals, _wrap)


def _frame(field, pose, seed) -> _Frame:
    lm = LandmarkSynth(field).frame(np.asarray(pose, dtype=float), np.random.default_rng(seed))
    readings = [_goal_readings(g) for g in lm.goals]
    return _Frame(np.ascontiguousarray(lm.lines.xy, dtype=float), np.ascontiguousarray(lm.lines.cov, dtype=float),
                  readings, _pack_goals(readings))


def _numpy_update(m, c: LocaliserConfig, mu0, P0, frame: _Frame, pitch: bool = True):
    """The Gauss-Newton pose update in numpy (``SelfLocaliser._update`` before it was compiled)."""
    pts, cov, readings = frame.pts, frame.cov, frame.readings
    info0 = np.zeros((4, 4))
    info0[:3, :3] = np.linalg.inv(P0)
    use_pitch = pitch and c.pitch_sigma > 0
    info0[3, 3] = 1.0 / c.pitch_sigma ** 2 if use_pitch else 1.0
    mu = np.append(mu0, 0.0)
    scale = min(1.0, c.line_effective_points / len(pts)) if len(pts) else 1.0
    px, py = pts[:, 0], pts[:, 1]
    ca, cb, cd = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    h = c.camera_height
    d = np.hypot(px, py)
    k = (d * d + h * h) / (h * np.maximum(d, 1e-6))
    vx, vy = (px * k, py * k) if use_pitch else (px * 0.0, py * 0.0)
    ny_grid = m.shape[1]
    goals = []
    g2 = c.goal_sigma_floor ** 2
    for reading_list in readings:
        cands = []
        for which, xy, pcov in reading_list:
            sinv = np.linalg.inv(pcov + np.eye(2) * g2)
            dp = np.hypot(xy[:, 0], xy[:, 1])
            v = xy * ((dp * dp + h * h) / (h * np.maximum(dp, 1e-6)))[:, None] if use_pitch else xy * 0.0
            for posts in m.posts:
                cands.append((posts[which], xy, sinv, v))
        goals.append(cands)
    rejected = False
    for _ in range(c.refine_iterations):
        rejected = False
        cs, sn = math.cos(mu[2]), math.sin(mu[2])
        e_p = mu[3]
        d0 = np.array([mu[0] - mu0[0], mu[1] - mu0[1], _wrap(mu[2] - mu0[2]), e_p])
        H = info0.copy()
        g = info0 @ d0
        if len(pts):
            qpx, qpy = px + e_p * vx, py + e_p * vy
            qx = mu[0] + cs * qpx - sn * qpy
            qy = mu[1] + sn * qpx + cs * qpy
            ix = np.clip(((qx - m.lo[0]) / m.cell).astype(np.int32), 0, m.shape[0] - 1)
            iy = np.clip(((qy - m.lo[1]) / m.cell).astype(np.int32), 0, ny_grid - 1)
            ln = m.line[ix * ny_grid + iy].astype(float)
            nx, ny = ln[:, 0], ln[:, 1]
            r = nx * qx + ny * qy - ln[:, 2]
            rx, ry = cs * nx + sn * ny, -sn * nx + cs * ny
            var = rx * rx * ca + 2.0 * rx * ry * cb + ry * ry * cd + c.refine_sigma_floor ** 2
            J = np.stack([nx, ny, nx * (-sn * qpx - cs * qpy) + ny * (cs * qpx - sn * qpy), rx * vx + ry * vy])
            z = np.abs(r) / np.sqrt(var)
            rw = np.where(z <= c.refine_huber, 1.0, c.refine_huber / np.maximum(z, 1e-12))
            wgt = np.where(z > 4 * c.refine_huber, 0.0, rw) / var * scale
            H += (J * wgt) @ J.T
            g += (J * wgt) @ r
        for cands in goals:
            best = None
            for posts, xy, sinv, v in cands:
                ex, ey = posts[:, 0] - mu[0], posts[:, 1] - mu[1]
                z = xy + e_p * v
                e = np.stack([cs * ex + sn * ey - z[:, 0], -sn * ex + cs * ey - z[:, 1]], 1)
                chi = float(np.einsum("ki,kij,kj->", e, sinv, e))
                if best is None or chi < best[0]:
                    best = (chi, e, sinv, ex, ey, v)
            chi, e, sinv, ex, ey, v = best
            if chi > 9.0 * len(e):
                rejected = rejected or len(e) == 2
                continue
            for j in range(len(e)):
                Jg = np.array([[-cs, -sn, -sn * ex[j] + cs * ey[j], -v[j, 0]],
                               [sn, -cs, -cs * ex[j] - sn * ey[j], -v[j, 1]]])
                H += Jg.T @ sinv[j] @ Jg
                g += Jg.T @ sinv[j] @ e[j]
        step = np.linalg.solve(H, g)
        mu = mu - step
        mu[2] = _wrap(mu[2])
        if abs(step[0]) + abs(step[1]) < 1e-3 and abs(step[2]) < 1e-3:
            break
    P = np.linalg.inv(H)[:3, :3]
    return mu[:3], 0.5 * (P + P.T), rejected


@pytest.mark.parametrize("field_name", ["division_b", "challenge_2021"])
def test_gauss_newton_is_the_numpy_update(field_name):
    field = get_field(field_name)
    loc = SelfLocaliser(field)
    c, m = loc.config, loc._model
    rng = np.random.default_rng(1)
    n_goal_frames = 0
    for k in range(40):
        true = np.array([rng.uniform(-2.5, 2.5), rng.uniform(-2.0, 2.0), rng.uniform(-math.pi, math.pi)])
        frame = _frame(field, true, k)
        n_goal_frames += bool(frame.readings)
        mu0 = true + rng.normal(0.0, [0.1, 0.1, 0.05])
        P0 = np.diag([0.1 ** 2, 0.1 ** 2, 0.05 ** 2])
        for pitch in (True, False):
            want_mu, want_P, want_rejected = _numpy_update(m, c, mu0, P0, frame, pitch)
            mu, P = loc._update(mu0, P0, frame, pitch=pitch)
            np.testing.assert_allclose(mu, want_mu, rtol=0, atol=1e-9)
            np.testing.assert_allclose(P, want_P, rtol=1e-7, atol=1e-15)
            assert loc._last_rejected == want_rejected
    assert n_goal_frames >= 5  # the goal part was exercised


def test_gauss_newton_refuses_a_diverged_update():
    field = get_field("division_b")
    loc = SelfLocaliser(field)
    frame = _frame(field, (0.5, 0.5, 0.3), 0)
    with pytest.raises(RuntimeError, match="diverged"):
        loc._update(np.array([0.5, 0.5, 0.3]), np.full((3, 3), np.nan), frame)


def _numpy_log_likelihood(loc: SelfLocaliser, p, frame: _Frame, floor, effective):
    """The particles' log-likelihood in float64 numpy, with the exact mixture (no table)."""
    c, m = loc.config, loc._model
    pts, cov = frame.pts, frame.cov
    cs, sn = np.cos(p[:, 2]), np.sin(p[:, 2])
    a, b, d = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    inv2s2 = 0.5 / (0.5 * (a + d) + np.sqrt(0.25 * (a - d) ** 2 + b * b) + floor ** 2)
    gx = p[:, None, 0] + cs[:, None] * pts[None, :, 0] - sn[:, None] * pts[None, :, 1]
    gy = p[:, None, 1] + sn[:, None] * pts[None, :, 0] + cs[:, None] * pts[None, :, 1]
    ix = np.clip(((gx - m.lo[0]) / m.cell).astype(int), 0, m.shape[0] - 1)
    iy = np.clip(((gy - m.lo[1]) / m.cell).astype(int), 0, m.shape[1] - 1)
    dist = m.dist[ix * m.shape[1] + iy].astype(float)
    eps = c.line_outlier
    ll = np.log((1 - eps) * np.exp(-dist ** 2 * inv2s2[None]) + eps).sum(axis=1)
    total, log_sum = ll * min(1.0, effective / len(pts)), ll.copy()
    for reading_list in frame.readings:
        best = np.full(len(p), -np.inf)
        for which, xy, pcov in reading_list:
            for posts in m.posts:
                q = np.zeros(len(p))
                for j, k in enumerate(which):
                    ex, ey = posts[k, 0] - p[:, 0], posts[k, 1] - p[:, 1]
                    r = np.stack([cs * ex + sn * ey - xy[j, 0], -sn * ex + cs * ey - xy[j, 1]], 1)
                    q -= 0.5 * np.einsum("ni,ij,nj->n", r, np.linalg.inv(pcov[j] + np.eye(2) * c.goal_sigma_floor ** 2), r)
                best = np.maximum(best, q)
        gl = np.log((1.0 - c.goal_outlier) * np.exp(best) + c.goal_outlier)
        total, log_sum = total + gl, log_sum + gl
    out = (p[:, 0] < m.wall_lo[0]) | (p[:, 0] > m.wall_hi[0]) | (p[:, 1] < m.wall_lo[1]) | (p[:, 1] > m.wall_hi[1])
    total = total + np.where(out, math.log(c.outside_weight), 0.0)
    n_obs = len(pts) + len(frame.readings)
    return total, np.exp(log_sum / n_obs), n_obs


def test_log_likelihood_is_the_numpy_mixture():
    field = get_field("division_b")
    loc = SelfLocaliser(field)
    rng = np.random.default_rng(2)
    n_goal_frames = 0
    for k in range(10):
        true = np.array([rng.uniform(-3.0, 3.0), rng.uniform(-2.0, 2.0), rng.uniform(-math.pi, math.pi)])
        frame = _frame(field, true, k)
        n_goal_frames += bool(frame.readings)
        p = np.concatenate([true + rng.normal(0.0, [0.3, 0.3, 0.2], (200, 3)),
                            rng.uniform([-5.5, -4.0, -math.pi], [5.5, 4.0, math.pi], (100, 3))])
        total, log_sum, n_obs = loc._log_likelihood(p, frame, 0.04, 12.0)
        want_total, want_per_obs, want_n = _numpy_log_likelihood(loc, p, frame, 0.04, 12.0)
        assert n_obs == want_n
        per_obs = np.exp(log_sum / n_obs)
        # the kernel tabulates the mixture in steps of 24 / 4096 of the exponent: at most that much per point
        step = np.log((1 - 0.1) * np.exp(-24.0 / 4096) + 0.1) - np.log(1.0)
        np.testing.assert_allclose(total, want_total, atol=abs(step) * len(frame.pts) + 1e-9)
        np.testing.assert_allclose(per_obs, want_per_obs, rtol=0.01)
        assert np.argmax(total) == np.argmax(want_total) or abs(total.max() - want_total[np.argmax(total)]) < 0.1
    assert n_goal_frames >= 2


def _numpy_clusters(p, w, lam, c: LocaliserConfig, symmetric: bool):
    """The particle clustering in numpy (``SelfLocaliser._clusters`` before it was compiled)."""
    n = len(p)
    nb_th = max(1, int(round(2 * math.pi / c.cluster_heading)))
    px, py, pth = p[:, 0], p[:, 1], p[:, 2]
    cth, sth = np.cos(pth), np.sin(pth)
    bx = np.floor(px / c.cluster_radius).astype(np.int64)
    by = np.floor(py / c.cluster_radius).astype(np.int64)
    bt = np.floor((pth + math.pi) / (2 * math.pi) * nb_th).astype(np.int64) % nb_th
    bx -= bx.min()
    by -= by.min()
    key = (bx * (int(by.max()) + 1) + by) * nb_th + bt
    free = np.ones(n, dtype=bool)
    out = []

    def mean_of(wm, sign):
        ws = wm * sign
        return np.array([np.dot(ws, px) / wm.sum(), np.dot(ws, py) / wm.sum(), math.atan2(np.dot(ws, sth), np.dot(ws, cth))])

    for _ in range(c.max_hypotheses):
        if not free.any():
            break
        seed = free & (key == int(np.argmax(np.bincount(key[free], weights=w[free]))))
        mean = mean_of(np.where(seed, w, 0.0), np.ones(n))
        along = cth * math.cos(mean[2]) + sth * math.sin(mean[2])
        direct = free & ((px - mean[0]) ** 2 + (py - mean[1]) ** 2 <= c.cluster_radius ** 2) & (along >= math.cos(c.cluster_heading))
        flip = np.zeros(n, dtype=bool)
        if symmetric:
            flip = free & ~direct & ((px + mean[0]) ** 2 + (py + mean[1]) ** 2 <= c.cluster_radius ** 2) & (-along >= math.cos(c.cluster_heading))
        member = direct | flip
        if not member.any():
            member, flip = seed, np.zeros(n, dtype=bool)
        sign = np.where(flip, -1.0, 1.0)
        wm = np.where(member, w, 0.0)
        share = float(wm.sum())
        if share < c.min_hypothesis_weight:
            break
        mean = mean_of(wm, sign)
        idx = np.flatnonzero(member)
        sg = sign[idx]
        rr = np.stack([px[idx] * sg - mean[0], py[idx] * sg - mean[1],
                       _wrap(pth[idx] + np.where(sg < 0, math.pi, 0.0) - mean[2])], axis=1)
        wi = w[idx] / share
        cov = (rr * wi[:, None]).T @ rr + np.eye(3) * 1e-6
        on_mean = 1.0
        if symmetric:
            lm = lam[idx] * sg
            known = np.isfinite(lm)
            on_mean = float(np.dot(wi[known], 0.5 * (1 + np.tanh(0.5 * lm[known]))) / wi[known].sum()) if known.any() else 0.5
            q = min(max(on_mean, 1e-9), 1 - 1e-9)
            lam[idx[~known]] = math.log(q / (1 - q)) * sg[~known]
        out.append((share, mean, cov, on_mean, member, flip))
        free &= ~member
    if symmetric:
        lam[~np.isfinite(lam)] = 0.0
    return out


@pytest.mark.parametrize("equal_weights", [False, True])  # equal: as after resampling, cells tie
@pytest.mark.parametrize("symmetric", [True, False])
def test_clusters_are_the_numpy_clusters(symmetric, equal_weights):
    c = LocaliserConfig()
    rng = np.random.default_rng(3)
    for _ in range(20):
        centres = rng.uniform([-4, -3, -math.pi], [4, 3, math.pi], (3, 3))
        parts = [ctr + rng.normal(0.0, [0.15, 0.15, 0.1], (int(rng.integers(20, 200)), 3)) for ctr in centres]
        parts.append(-centres[0] * np.array([1, 1, 0]) + np.array([0, 0, centres[0, 2] + math.pi])
                     + rng.normal(0.0, [0.15, 0.15, 0.1], (80, 3)))  # the first cluster's mirror image
        parts.append(rng.uniform([-5, -4, -math.pi], [5, 4, math.pi], (100, 3)))
        p = np.concatenate(parts)
        p[:, 2] = _wrap(p[:, 2])
        w = np.full(len(p), 1.0 / len(p)) if equal_weights else rng.random(len(p))
        w /= w.sum()
        lam = np.where(rng.random(len(p)) < 0.3, np.nan, rng.normal(0.0, 3.0, len(p)))
        lam_want = lam.copy()
        want = _numpy_clusters(p, w, lam_want, c, symmetric)
        got = kernels.clusters(p, w, lam, c.cluster_radius, c.cluster_heading, c.max_hypotheses,
                               c.min_hypothesis_weight, symmetric)
        n, shares, means, covs, on_means, members, flips = got
        assert n == len(want) >= 2
        for i, (share, mean, cov, on_mean, member, flip) in enumerate(want):
            assert np.array_equal(members[i], member) and np.array_equal(flips[i], flip)
            np.testing.assert_allclose([shares[i], on_means[i]], [share, on_mean], rtol=1e-12)
            np.testing.assert_allclose(means[i], mean, atol=1e-12)
            np.testing.assert_allclose(covs[i], cov, atol=1e-12)
        np.testing.assert_allclose(lam, lam_want, atol=1e-12)


def test_systematic_pick_is_numpys_low_variance_resampling():
    rng = np.random.default_rng(8)
    for n_in, n_out in ((300, 270), (1000, 1000), (50, 300), (1, 5)):
        w = rng.random(n_in) ** 4
        w[rng.random(n_in) < 0.2] = 0.0
        w[0] += 1e-3
        w /= w.sum()
        u0 = float(rng.random())
        cum = np.cumsum(w)
        cum[-1] = 1.0
        want = np.searchsorted(cum, (u0 + np.arange(n_out)) / n_out)
        assert np.array_equal(kernels.systematic_pick(w, u0, n_out), want)


def test_reweight_is_bayes_rule():
    rng = np.random.default_rng(6)
    w = rng.random(300)
    w /= w.sum()
    w[:5] = 0.0
    loglik, log_sum = rng.normal(-40.0, 10.0, 300), rng.normal(-30.0, 5.0, 300)
    new, quality, ess = kernels.reweight(w, loglik, log_sum, 25)
    want = np.maximum(w, 1e-300) * np.exp(loglik - loglik.max())
    want /= want.sum()
    np.testing.assert_allclose(new, want, rtol=1e-9, atol=1e-300)
    assert quality == pytest.approx(float(np.dot(w, np.exp(log_sum / 25))), rel=1e-12)
    assert ess == pytest.approx(1.0 / float(np.dot(want, want)), rel=1e-9)
    assert kernels.reweight(w, loglik, log_sum, 0)[1] == pytest.approx(w.sum())


def test_anchor_odds_favour_the_anchored_half():
    rng = np.random.default_rng(7)
    p = rng.uniform([-4, -3, -math.pi], [4, 3, math.pi], (40, 3))
    anchors, weights, s2 = np.array([[1.0, 0.5], [-2.0, 1.0]]), np.array([0.7, 0.3]), 8.0
    got = kernels.anchor_odds(p, anchors, weights, s2)
    bump = lambda q: sum(wk * np.exp(-((q[:, 0] - a[0]) ** 2 + (q[:, 1] - a[1]) ** 2) / s2)  # noqa: E731
                         for wk, a in zip(weights, anchors))
    want = np.clip(np.log(bump(p) + 1e-300) - np.log(bump(-p) + 1e-300), -30, 30)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert got[np.argmin(np.hypot(p[:, 0] - 1.0, p[:, 1] - 0.5))] > 0


def test_move_particles_is_the_odometry_model():
    rng = np.random.default_rng(4)
    p = rng.uniform([-4, -3, -math.pi], [4, 3, math.pi], (50, 3))
    noise = np.random.default_rng(7).standard_normal((50, 3))  # the kernel's draws from the same stream
    want = p.copy()
    dx, dy = 0.03 + 0.01 * noise[:, 0], -0.02 + 0.01 * noise[:, 1]
    want[:, 0] += np.cos(p[:, 2]) * dx - np.sin(p[:, 2]) * dy
    want[:, 1] += np.sin(p[:, 2]) * dx + np.cos(p[:, 2]) * dy
    want[:, 2] = _wrap(p[:, 2] + 0.1 + 0.02 * noise[:, 2])
    drawn = np.random.default_rng(7)
    kernels.move_particles(p, drawn, 0.03, -0.02, 0.1, 0.01, 0.02)
    np.testing.assert_allclose(p, want, atol=1e-12)
    # and the generator has moved on by exactly those draws
    after = np.random.default_rng(7)
    after.standard_normal((50, 3))
    assert drawn.random() == after.random()


def test_predict_and_cholesky_are_numpys():
    mu, P = kernels.predict_pose(np.array([1.0, -0.5, 3.1]), np.diag([0.01, 0.02, 0.003]), 0.05, 0.02, 0.1, 0.01, 0.02)
    cs, sn = math.cos(3.1), math.sin(3.1)
    F = np.array([[1, 0, -sn * 0.05 - cs * 0.02], [0, 1, cs * 0.05 - sn * 0.02], [0, 0, 1]])
    np.testing.assert_allclose(mu, [1 + cs * 0.05 - sn * 0.02, -0.5 + sn * 0.05 + cs * 0.02, _wrap(3.2)], atol=1e-12)
    np.testing.assert_allclose(P, F @ np.diag([0.01, 0.02, 0.003]) @ F.T + np.diag([1e-4, 1e-4, 4e-4]), atol=1e-15)
    A = np.array([[0.04, 0.01, 0.002], [0.01, 0.09, -0.003], [0.002, -0.003, 0.01]])
    np.testing.assert_allclose(kernels.cholesky3(A, 1e-8), np.linalg.cholesky(A + np.eye(3) * 1e-8), atol=1e-14)


def test_the_localiser_still_finds_the_pose_with_the_kernels():
    """End to end on synthetic Division B frames of a standing robot, from a prior 0.3 m / 0.3 rad around it:
    known and right within a few centimetres."""
    field = get_field("division_b")
    true = np.array([2.0, -1.0, 2.0])
    for seed in range(3):
        synth, rng = LandmarkSynth(field), np.random.default_rng(seed)
        loc = SelfLocaliser(field)
        loc.reset(PosePrior.around(true[0], true[1], 0.3, true[2], 0.3), seed=seed)
        for _ in range(60):
            b = loc.step(synth.frame(true, rng), synth.odometry(true, true, rng), 1 / 30)
        assert b.known and math.hypot(b.best.x - true[0], b.best.y - true[1]) < 0.05, seed
    assert _field_model(field, loc.config.grid_cell) is loc._model


def test_warm_up_compiles_what_the_localiser_calls(tmp_path):
    """After ``SelfLocaliser`` is built (which warms the kernels up), a run on both fields compiles nothing
    more: every kernel keeps the one signature warm_up gave it, so no frame of a trial waits for numba."""
    import subprocess
    import sys
    from pathlib import Path

    code = """
import numpy as np
from perception import localiser_kernels as k
from perception.field import get_field
from perception.landmark_synth import LandmarkSynth, random_trajectory
from perception.self_localiser import PosePrior, SelfLocaliser
for name in ("division_b", "challenge_2021"):
    f = get_field(name)
    loc = SelfLocaliser(f)
    before = {n: len(getattr(k, n).signatures) for n in k.__all__ if n != "warm_up"}
    synth, rng = LandmarkSynth(f), np.random.default_rng(0)
    traj = random_trajectory(f, 200, 1 / 30, rng)
    loc.reset(PosePrior.from_goal_hint(np.array([2.5, 0.3]), 0.5), seed=0)
    for i in range(1, len(traj)):
        loc.step(synth.frame(traj[i], rng), synth.odometry(traj[i - 1], traj[i], rng), 1 / 30)
    after = {n: len(getattr(k, n).signatures) for n in k.__all__ if n != "warm_up"}
    assert set(before.values()) == {1} and after == before, (before, after)
print("ok")
"""
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]
