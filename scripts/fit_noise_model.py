#!/usr/bin/env python
"""Fit the state mode's sensor noise model to the real perception pipeline.

Renders many random scenes with the onboard renderer (domain randomisation on), runs each frame through the
pipeline the robot runs (detector -> filters -> ground localisation -> tracker, fed with exact odometry over
short sequences of frames) and compares, slot by slot, what the pipeline reports as *measured now* with
what the state mode's ideal sensor (zero noise) calls visible. From that it fits, per object kind
(ball, goal, robot):

- detection probability p(d, e) = p_max / (1 + exp((d - d50) / d_scale)) / (1 + exp((near50 - d) / near_scale))
  / (1 + exp((e - edge50) / edge_scale)) of an ideal-visible object, d = distance (m), e = |bearing| / half
  the horizontal field of view, by maximum likelihood (Nelder-Mead); the near term only for the goal;
- dropout persistence: the lag-1 correlation of misses between consecutive frames;
- false-positive rate: frames where the pipeline reports a slot measured that the ideal sensor does not see;
- position error: radial (along the line of sight) sigma = a + b d + c d^2 and lateral sigma = a + b d for
  the ball (least squares on per-distance-bin RMS errors, coefficients >= 0), and per other kind those
  curves scaled plus a floor in quadrature (``radial_scale``, ``radial_floor``, ``lateral_*``).

Writes the parameters as JSON (default ``ssl_blackout_env/noise_model.json``, which
``ssl_blackout_env.sensor`` loads as the ``NoiseModel`` defaults) and a model-vs-measurement plot (PNG).

    nice -n 10 python scripts/fit_noise_model.py --scenes 400
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("ball", "goal", "robot")


# --- scenes -----------------------------------------------------------------------------------------------
def _in_view_point(rng, pose, d_range, bearing):
    d = rng.uniform(*d_range)
    b = rng.uniform(-bearing, bearing) + pose[2]
    return np.array([pose[0] + d * math.cos(b), pose[1] + d * math.sin(b)])


def sample_scene(rng: np.random.Generator, field):
    """A random snapshot that often has the ball, the target goal and a robot in view."""
    from ssl_blackout_env.scene import Scene

    side = int(rng.choice([-1, 1]))
    hl, hw = field.half_length, field.half_width
    if rng.random() < 0.5:
        g = field.goal_centre(side)
        d, phi = rng.uniform(0.4, 4.0), rng.uniform(-1.3, 1.3)
        pos = g + d * np.array([-side * math.cos(phi), math.sin(phi)])
        pos = np.clip(pos, [-hl + 0.1, -hw + 0.1], [hl - 0.1, hw - 0.1])
        heading = math.atan2(g[1] - pos[1], g[0] - pos[0]) + rng.uniform(-0.6, 0.6)
    else:
        pos = rng.uniform([-hl, -hw], [hl, hw])
        heading = rng.uniform(-math.pi, math.pi)
    ego = np.array([pos[0], pos[1], heading])
    lo, hi = [-hl - 0.2, -hw - 0.2], [hl + 0.2, hw + 0.2]
    for _ in range(20):
        ball = _in_view_point(rng, ego, (0.12, 4.2), 0.6) if rng.random() < 0.8 else rng.uniform(lo, hi)
        if np.hypot(*(ball - ego[:2])) > 0.12 and np.all(ball > lo) and np.all(ball < hi):
            break
    robots = []
    if rng.random() < 0.6:
        for _ in range(20):
            r = _in_view_point(rng, ego, (0.35, 4.2), 0.6) if rng.random() < 0.75 else rng.uniform(lo, hi)
            if np.hypot(*(r - ego[:2])) > 0.3 and np.hypot(*(r - ball)) > 0.13:
                robots.append(np.array([r[0], r[1], rng.uniform(-math.pi, math.pi)]))
                break
    return Scene(ego=ego, ball=np.array([ball[0], ball[1], 0.0215]), robots=tuple(robots), target_side=side,
                 field=field)


def moved(scene, rng, dt, vel):
    from dataclasses import replace

    x, y, th = scene.ego
    vx, vy, om = vel
    c, s = math.cos(th), math.sin(th)
    ego = np.array([x + (c * vx - s * vy) * dt, y + (s * vx + c * vy) * dt, th + om * dt])
    return replace(scene, ego=ego)


# --- measurement ----------------------------------------------------------------------------------------
def collect(args) -> dict:
    from perception.camera import DEFAULT_CAMERA, field_to_robot
    from perception.field import get_field
    from perception.localization import GroundLocalizer
    from perception.memory import OdometryDelta
    from perception.pipeline import PerceptionPipeline, PipelineConfig
    from ssl_blackout_env.onboard import DomainRandomization, OnboardRenderer, RenderConfig
    from ssl_blackout_env.perception_obs import scaled_pose_jitter
    from ssl_blackout_env.sensor import DETECTION_RANGE, IdealSensor, NoiseModel, NormalStream

    field = get_field(args.field)
    camera = DEFAULT_CAMERA
    rng = np.random.default_rng(args.seed)
    dr = scaled_pose_jitter(DomainRandomization(), args.pose_jitter) if args.randomize else None
    renderer = OnboardRenderer(camera, RenderConfig(randomization=dr))
    if args.model == "ground_truth":
        detector = None
    else:
        from perception.detector import Detector

        detector = Detector(model_path=args.model, threads=args.threads)
    pipe = PerceptionPipeline(camera, None, GroundLocalizer(camera), config=PipelineConfig(field=field))
    ideal = IdealSensor(camera, NoiseModel.zero(), DETECTION_RANGE)
    normals = NormalStream(np.random.default_rng(0))
    dt = 1.0 / 30.0
    rows = []  # (kind_index, slot_index, scene, frame, ideal_vis, pipe_vis, d, e, err_r, err_l)
    half_fov = camera.hfov / 2
    slots = ("ball", "goal_centre", "goal_post_left", "goal_post_right", "robot")
    kind_of = {"ball": 0, "goal_centre": 1, "goal_post_left": 1, "goal_post_right": 1, "robot": 2}
    n_frames = 0
    t0 = time.perf_counter()
    for si in range(args.scenes):
        scene = sample_scene(rng, field)
        vel = (rng.uniform(-0.3, 0.8), rng.uniform(-0.3, 0.3), rng.uniform(-2.0, 2.0))
        hint = field_to_robot(field.goal_centre(scene.target_side), scene.ego)[:2] + rng.normal(0, 0.5, 2)
        pipe.reset(goal_hint=hint)
        prev_pose = None
        for fi in range(args.frames):
            if fi > 0:
                prev_pose = scene.ego
                scene = moved(scene, rng, dt, vel)
            frame, boxes = renderer.render(scene, rng=rng if args.randomize else None)
            dets = [b.to_detection() for b in boxes] if detector is None else detector.detect(frame)
            odom = OdometryDelta() if prev_pose is None else OdometryDelta.between(prev_pose, scene.ego)
            out = pipe.process_detections(dets, odom, 0.0 if prev_pose is None else dt)
            n_frames += 1
            posts = field.goal_posts(scene.target_side)
            goal_pts = tuple(tuple(float(v) for v in p) for p in (field.goal_centre(scene.target_side), posts[0], posts[1]))
            measured = ideal.measure(tuple(float(v) for v in scene.ego), tuple(float(v) for v in scene.ball[:2]),
                                     goal_pts, tuple(tuple(float(v) for v in r) for r in scene.robots), normals)
            truth = {
                "ball": field_to_robot(scene.ball[:2], scene.ego),
                "goal_centre": field_to_robot(np.array(goal_pts[0]), scene.ego),
                "goal_post_left": field_to_robot(np.array(goal_pts[1]), scene.ego),
                "goal_post_right": field_to_robot(np.array(goal_pts[2]), scene.ego),
            }
            if "robot" in measured:
                truth["robot"] = np.array(measured["robot"][:2])
            elif scene.robots:
                rel = [field_to_robot(r[:2], scene.ego) for r in scene.robots]
                truth["robot"] = min(rel, key=lambda p: float(np.hypot(*p)))
            if fi < args.warmup:
                continue
            for name in slots:
                iv = name in measured
                p = out.percepts_by_slot.get(name)
                pv = p is not None and p.visible
                if not (iv or pv) or name not in truth:
                    continue
                t = truth[name]
                d = float(np.hypot(*t))
                e = abs(math.atan2(t[1], t[0])) / half_fov
                er = el = math.nan
                if pv:
                    u = t / max(d, 1e-9)
                    diff = p.xy - t
                    er = float(diff @ u)
                    el = float(diff[1] * u[0] - diff[0] * u[1])
                rows.append((kind_of[name], slots.index(name), si, fi, iv, pv, d, e, er, el))
        if (si + 1) % max(1, args.scenes // 10) == 0:
            rate = n_frames / (time.perf_counter() - t0)
            print(f"  {si + 1}/{args.scenes} scenes, {n_frames} frames, {rate:.1f} frames/s", file=sys.stderr)
    a = np.array(rows, dtype=float)
    return {"rows": a, "frames": n_frames, "half_fov": half_fov}


# --- fitting --------------------------------------------------------------------------------------------
def nelder_mead(f, x0, step, iters=600, tol=1e-9):
    n = len(x0)
    pts = [np.asarray(x0, float)]
    for i in range(n):
        x = pts[0].copy()
        x[i] += step[i]
        pts.append(x)
    vals = [f(p) for p in pts]
    for _ in range(iters):
        order = np.argsort(vals)
        pts = [pts[i] for i in order]
        vals = [vals[i] for i in order]
        if abs(vals[-1] - vals[0]) < tol:
            break
        c = np.mean(pts[:-1], axis=0)
        xr = c + (c - pts[-1])
        fr = f(xr)
        if fr < vals[0]:
            xe = c + 2 * (c - pts[-1])
            fe = f(xe)
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = c + 0.5 * (pts[-1] - c)
            fc = f(xc)
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:
                pts = [pts[0] + 0.5 * (p - pts[0]) for p in pts]
                vals = [f(p) for p in pts]
    i = int(np.argmin(vals))
    return pts[i], vals[i]


def _sig(x):
    return 1 / (1 + np.exp(np.clip(x, -700, 700)))


def detection_prob(params, d, e):
    p_max, d50, d_scale, e50, e_scale, n50, n_scale = params
    return p_max * _sig((d - d50) / d_scale) * _sig((n50 - d) / n_scale) * _sig((e - e50) / e_scale)


def fit_detection(d, e, y, near: bool):
    """Maximum-likelihood fit of ``detection_prob`` to hits ``y`` (0/1); ``near``: fit the near-range term."""

    def unpack(z):
        n50, ns = (z[5], math.exp(z[6])) if near else (-50.0, 1.0)
        return (1 / (1 + math.exp(-z[0])), z[1], math.exp(z[2]), z[3], math.exp(z[4]), n50, ns)

    def nll(z):
        p = np.clip(detection_prob(unpack(z), d, e), 1e-6, 1 - 1e-6)
        return -float(np.sum(y * np.log(p) + (1 - y) * np.log(1 - p)))

    best = None
    starts = ([3.0, 3.5, math.log(0.3), 1.0, math.log(0.05)], [1.0, 2.5, math.log(0.6), 0.9, math.log(0.1)])
    for z0 in starts:
        z0 = z0 + ([1.0, math.log(0.2)] if near else [])
        z, v = nelder_mead(nll, z0, [0.5] * len(z0), iters=1500)
        if best is None or v < best[1]:
            best = (z, v)
    p = unpack(best[0])

    # Keep the numbers finite and meaningful when the data never shows a fall-off.
    def lim(v, lo, hi):
        return float(min(max(v, lo), hi))

    return {"p_max": float(p[0]), "d50": lim(p[1], 0.0, 50.0), "d_scale": lim(p[2], 1e-3, 10.0),
            "edge50": lim(p[3], 0.0, 50.0), "edge_scale": lim(p[4], 1e-3, 10.0),
            "near50": lim(p[5], -50.0, 10.0), "near_scale": lim(p[6], 1e-3, 10.0)}


def binned_rms(d, err, edges, trim=0.02):
    centres, rms, counts = [], [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (d >= lo) & (d < hi) & np.isfinite(err)
        if m.sum() < 8:
            continue
        x = np.sort(np.abs(err[m]))
        x = x[: max(1, int(math.ceil(len(x) * (1 - trim))))]
        centres.append(float(np.mean(d[m])))
        rms.append(float(np.sqrt(np.mean(x**2))))
        counts.append(int(m.sum()))
    return np.array(centres), np.array(rms), np.array(counts)


def nonneg_poly_fit(x, y, w, degree):
    """Least squares y ~ sum c_k x^k with all c_k >= 0 (exhaustive over active sets; degree <= 2)."""
    import itertools

    best = None
    A_full = np.stack([x**k for k in range(degree + 1)], axis=1)
    for r in range(1, degree + 2):
        for subset in itertools.combinations(range(degree + 1), r):
            A = A_full[:, subset] * w[:, None]
            c, *_ = np.linalg.lstsq(A, y * w, rcond=None)
            if np.any(c < 0):
                continue
            full = np.zeros(degree + 1)
            full[list(subset)] = c
            res = float(np.sum(((A_full @ full) - y) ** 2 * w**2))
            if best is None or res < best[0]:
                best = (res, full)
    return best[1] if best is not None else np.zeros(degree + 1)


def nonneg_poly_fit_matrix(A, y, w):
    """Least squares ``A c ~ y`` (2 columns) with ``c >= 0``, weights ``w``."""
    best = None
    for cols in ((0, 1), (0,), (1,)):
        c, *_ = np.linalg.lstsq(A[:, cols] * w[:, None], y * w, rcond=None)
        if np.any(c < 0):
            continue
        full = np.zeros(2)
        full[list(cols)] = c
        res = float(np.sum(((A @ full) - y) ** 2 * w**2))
        if best is None or res < best[0]:
            best = (res, full)
    return tuple(best[1]) if best is not None else (0.0, 0.0)


def fit(data: dict, edges) -> tuple[dict, dict]:
    from ssl_blackout_env.sensor import NoiseModel

    a = data["rows"]
    kind, slot, scene, frame, iv, pv, d, e, er, el = (a[:, i] for i in range(10))
    iv, pv = iv.astype(bool), pv.astype(bool)
    params: dict = {}
    measured: dict = {}
    # Position error of the ball defines the base curves.
    both = iv & pv
    ball = both & (kind == 0)
    cr, rr, nr = binned_rms(d[ball], er[ball], edges)
    cl, rl, nl = binned_rms(d[ball], el[ball], edges)
    rad = nonneg_poly_fit(cr, rr, np.sqrt(nr), 2)
    lat = nonneg_poly_fit(cl, rl, np.sqrt(nl), 1)
    params.update(radial_base=float(rad[0]), radial_per_m=float(rad[1]), radial_per_m2=float(rad[2]),
                  lateral_base=float(lat[0]), lateral_per_m=float(lat[1]))

    def base_r(x):
        return rad[0] + rad[1] * x + rad[2] * x * x

    def base_l(x):
        return lat[0] + lat[1] * x

    for k, name in enumerate(KINDS):
        sel = kind == k
        # Detection, per frame and object (goal: the centre slot stands for the goal).
        dsel = sel & iv & ((slot == 1) if name == "goal" else True)
        y = pv[dsel].astype(float)
        if dsel.sum() >= 20:
            det = fit_detection(d[dsel], e[dsel], y, near=name == "goal")
        else:  # too few visible objects of this kind to say anything: perfect detection
            det = {k: v for k, v in NoiseModel.unfitted().to_dict()[name].items()
                   if k in ("p_max", "d50", "d_scale", "edge50", "edge_scale", "near50", "near_scale")}
        # Persistence: correlation of the hit indicator between consecutive frames of one scene.
        idx = np.flatnonzero(dsel)
        key = {(int(scene[i]), int(frame[i])): pv[i] for i in idx}
        pairs = [(key[(s, f - 1)], h) for (s, f), h in key.items() if (s, f - 1) in key]
        rho = 0.0
        if len(pairs) >= 20:
            pa = np.array(pairs, dtype=float)
            if pa[:, 0].std() > 0 and pa[:, 1].std() > 0:
                rho = float(max(0.0, min(0.95, np.corrcoef(pa[:, 0], pa[:, 1])[0, 1])))
        # False positives: slot reported measured while the ideal sensor does not see it, and nowhere near where
        # the object really is. An object just beyond the ideal sensor's range or image border, measured with
        # a large error, is no false positive (the state mode has no such case; it is counted as "extra").
        err = np.hypot(er, el)
        near_truth = np.nan_to_num(err, nan=np.inf) < np.maximum(1.0, 0.5 * d)
        gsel = sel & ~iv & pv & ((slot == 1) if name == "goal" else True)
        fsel = gsel & ~near_truth
        fp_rate = float(fsel.sum()) / max(1, data["frames"])
        # Error of the other kinds: the ball curves scaled, plus a floor, in quadrature (least squares on the
        # per-bin variances, both coefficients >= 0).
        esel = sel & both
        extra = {"radial_scale": 1.0, "lateral_scale": 1.0, "radial_floor": 0.0, "lateral_floor": 0.0}
        if name != "ball" and esel.sum() >= 8:
            for axis, err_k, base in (("radial", er, base_r), ("lateral", el, base_l)):
                cx, rx, nx = binned_rms(d[esel], err_k[esel], edges)
                if len(cx) == 0:
                    continue
                A = np.stack([base(cx) ** 2, np.ones_like(cx)], axis=1)
                k2, f2 = nonneg_poly_fit_matrix(A, rx**2, np.sqrt(nx))
                extra[f"{axis}_scale"] = float(min(math.sqrt(k2), 100.0))
                extra[f"{axis}_floor"] = float(math.sqrt(f2))
        params[name] = dict(det, persistence=rho, false_positive_rate=fp_rate, **extra)
        # Measurements for the plot.
        db = np.digitize(d[dsel], edges)
        eb = np.linspace(0, 1.2, 13)
        ebin = np.digitize(e[dsel], eb)
        measured[name] = {
            "det_d": [(float(np.mean(d[dsel][db == i])), float(np.mean(y[db == i])), int((db == i).sum()))
                      for i in range(1, len(edges)) if (db == i).sum() >= 5],
            "det_e": [(float(np.mean(e[dsel][ebin == i])), float(np.mean(y[ebin == i])), int((ebin == i).sum()))
                      for i in range(1, len(eb)) if (ebin == i).sum() >= 5],
            "rad": binned_rms(d[esel], er[esel], edges)[:2],
            "lat": binned_rms(d[esel], el[esel], edges)[:2],
            "n_visible": int(dsel.sum()),
            "n_hits": int(y.sum()),
            "n_pairs": len(pairs),
            "n_fp": int(fsel.sum()),
            "n_extra": int((gsel & near_truth).sum()),
            "bias_r": float(np.nanmedian(er[esel])) if esel.any() else math.nan,
        }
    return params, measured


def _output_file(path: Path, default_name: str, flag: str) -> Path:
    """The file ``flag`` names: ``path``, or ``path/default_name`` when ``path`` is a folder; its folder is
    created now and its suffix must be ``default_name``'s (SystemExit with one line otherwise)."""
    path = Path(path)
    if path.is_dir():
        path = path / default_name
    suffix = Path(default_name).suffix
    if path.suffix.lower() != suffix:
        raise SystemExit(f"{flag} {path}: expected a {suffix} file or a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SystemExit(f"{flag} {path}: cannot create its folder: {exc}") from None
    return path


def plot(params: dict, measured: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ssl_blackout_env.sensor import DetectionModel, NoiseModel

    model = NoiseModel.from_dict(params)
    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    dd = np.linspace(0.05, 4.5, 100)
    colors = {"ball": "tab:orange", "goal": "tab:blue", "robot": "tab:green"}
    for name in KINDS:
        m, dm = measured[name], getattr(model, name)
        assert isinstance(dm, DetectionModel)
        c = colors[name]
        if m["det_d"]:
            x, y, _ = zip(*m["det_d"])
            ax[0, 0].plot(x, y, "o", color=c, label=f"{name} measured")
        ax[0, 0].plot(dd, [dm.probability(v, 0.3) for v in dd], "-", color=c, label=f"{name} model (|e|=0.3)")
        if m["det_e"]:
            x, y, _ = zip(*m["det_e"])
            ax[0, 1].plot(x, y, "o", color=c)
        ee = np.linspace(0, 1.2, 60)
        ax[0, 1].plot(ee, [dm.probability(1.5, v) for v in ee], "-", color=c, label=f"{name} model (d=1.5 m)")
        for k, key in ((0, "rad"), (1, "lat")):
            x, y = m[key]
            if len(x):
                ax[1, k].plot(x, y, "o", color=c, label=f"{name} measured RMS")
            base = np.array([model.sigmas(v) for v in dd])[:, k]
            scale, floor = ((dm.radial_scale, dm.radial_floor), (dm.lateral_scale, dm.lateral_floor))[k]
            s = np.sqrt((scale * base) ** 2 + floor**2)
            ax[1, k].plot(dd, s, "-", color=c, label=f"{name} model")
    ax[0, 0].set(xlabel="distance (m)", ylabel="P(measured | visible)", title="detection vs distance", ylim=(0, 1.05))
    ax[0, 1].set(xlabel="|bearing| / half FOV", ylabel="P(measured | visible)", title="detection vs bearing", ylim=(0, 1.05))
    ax[1, 0].set(xlabel="distance (m)", ylabel="m", title="radial error")
    ax[1, 1].set(xlabel="distance (m)", ylabel="m", title="lateral error")
    for a in ax.flat:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", type=int, default=400, help="random scenes (default 400)")
    p.add_argument("--frames", type=int, default=24, help="frames per scene, the robot moving (default 24)")
    p.add_argument("--warmup", type=int, default=8,
                   help="first frames of each scene left out of the statistics, while the tracker starts (default 2)")
    p.add_argument("--pose-jitter", type=float, default=0.5,
                   help="scale of the renderer's per-frame camera pose jitter (default 0.5: pitch +-0.5 deg, "
                        "the perception mode's default; 1 = the detector's training randomisation)")
    p.add_argument("--model", default=str(ROOT / "models" / "detector.onnx"),
                   help="ONNX detector, or 'ground_truth' for the renderer's boxes")
    p.add_argument("--threads", type=int, default=None, help="onnxruntime threads")
    p.add_argument("--field", default="division_b")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-randomize", dest="randomize", action="store_false", help="no domain randomisation")
    p.add_argument("--out", type=Path, default=ROOT / "ssl_blackout_env" / "noise_model.json")
    p.add_argument("--plot", type=Path, default=ROOT / "docs" / "noise_model.png")
    args = p.parse_args(argv)
    if args.scenes < 10 or args.frames < 2 or not 0 <= args.warmup < args.frames - 1:
        raise SystemExit("need --scenes >= 10, --frames >= 2 and 0 <= --warmup < frames - 1")
    if args.pose_jitter < 0:
        raise SystemExit("--pose-jitter must be >= 0")
    if args.model != "ground_truth" and not Path(args.model).is_file():
        raise SystemExit(f"detector model not found: {args.model} (pass --model ground_truth to use renderer boxes)")
    # Both outputs settled before the (long) measurement: a folder gets the default file name inside it.
    args.out = _output_file(args.out, "noise_model.json", "--out")
    args.plot = _output_file(args.plot, "noise_model.png", "--plot")
    t0 = time.perf_counter()
    data = collect(args)
    edges = np.array([0.0, 0.3, 0.6, 0.9, 1.2, 1.6, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0])
    params, measured = fit(data, edges)
    from ssl_blackout_env.sensor import NoiseModel

    base = NoiseModel()
    out = NoiseModel.from_dict({**base.to_dict(), **params}).to_dict()
    out["_fit"] = {
        "command": "python scripts/fit_noise_model.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "model": Path(args.model).name, "scenes": args.scenes, "frames": data["frames"],
        "randomized": args.randomize, "seconds": round(time.perf_counter() - t0, 1),
        "counts": {k: {n: measured[k][n] for n in ("n_visible", "n_hits", "n_pairs", "n_fp", "n_extra")} for k in KINDS},
    }
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    plot(params, measured, args.plot, f"noise model fit: {data['frames']} frames, detector {Path(args.model).name}")
    print(f"{data['frames']} frames in {time.perf_counter() - t0:.0f} s; wrote {args.out} and {args.plot}")
    print(f"position (ball): radial = {params['radial_base']:.4f} + {params['radial_per_m']:.4f} d + "
          f"{params['radial_per_m2']:.4f} d^2 m; lateral = {params['lateral_base']:.4f} + {params['lateral_per_m']:.4f} d m")
    print(f"{'kind':6s} {'visible':>8s} {'hit %':>6s} {'p_max':>6s} {'d50':>6s} {'d_scale':>7s} {'edge50':>6s} "
          f"{'persist':>7s} {'fp/frame':>8s} {'floor r/l':>9s} {'bias_r':>7s} {'extra':>5s}")
    for k in KINDS:
        q, m = params[k], measured[k]
        hit = 100 * m["n_hits"] / max(1, m["n_visible"])
        print(f"{k:6s} {m['n_visible']:8d} {hit:6.1f} {q['p_max']:6.3f} {q['d50']:6.2f} {q['d_scale']:7.3f} "
              f"{q['edge50']:6.2f} {q['persistence']:7.3f} {q['false_positive_rate']:8.4f} "
              f"{q['radial_floor']:4.2f}/{q['lateral_floor']:<4.2f} "
              f"{m['bias_r']:7.3f} {m['n_extra']:5d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
