"""``ssl-blackout calibrate ball TRACK.csv``: fit the two-phase ball model to a recorded ball track."""

from __future__ import annotations

import json
from pathlib import Path


def register(groups) -> None:
    p = groups["calibrate"].add_parser(
        "ball",
        help="two-phase ball deceleration (sliding, rolling, switch) from a recorded ball track",
        description="Fit the two-phase ball model (sliding and rolling decelerations, switch fraction, kick "
        "speed) to a straight track of one kicked ball: a CSV with the columns t, x, y (seconds, metres), "
        "e.g. exported from an SSL-Vision log or the robot's own camera, starting with the ball at rest or "
        "at the kick. Writes a model file for gym.make(..., ball_model=PATH) and the robot config.",
    )
    p.add_argument("track", help="CSV with the columns t, x, y")
    p.add_argument("--out", help="model file to write, .json or .toml (default: TRACK's name with .ball.json)")
    p.add_argument("--json", action="store_true", help="print the fit as JSON (a_slide, a_roll, k_switch, v0, rmse_m, ...)")
    p.add_argument("--plot", help="write a plot of the track, the fit and its residuals (PNG)")
    p.add_argument("--max-offset", type=float, default=None,
                   help="largest distance (m) of a point from the track's line before it counts as curved (default 0.03)")
    p.set_defaults(func=_ball)


def default_model_path(track: "str | Path") -> Path:
    track = Path(track)
    return track.with_name(track.stem + ".ball.json")


def _ball(args) -> int:
    from perception.ball_fit import MAX_OFFSET, fit_file
    from perception.ball_model import save_ball_model

    out = Path(args.out) if args.out else default_model_path(args.track)
    if out.suffix.lower() not in (".json", ".toml"):
        raise ValueError(f"--out {out}: a ball model file must end in .json or .toml")
    if not out.parent.is_dir():
        raise ValueError(f"--out {out}: folder {out.parent} does not exist")
    if args.plot is not None:
        plot = Path(args.plot)
        if plot.suffix.lower() != ".png":
            raise ValueError(f"--plot {plot}: must end in .png")
        if not plot.parent.is_dir():
            raise ValueError(f"--plot {plot}: folder {plot.parent} does not exist")
    max_offset = MAX_OFFSET if args.max_offset is None else args.max_offset
    if not max_offset > 0:
        raise ValueError(f"--max-offset must be positive, got {max_offset}")
    fit = fit_file(args.track, max_offset)
    stats = {k: v for k, v in fit.to_dict().items() if k not in fit.model.to_dict()}
    save_ball_model(fit.model, out, source=f"ssl-blackout calibrate ball {Path(args.track).name}",
                    fit={"track": str(args.track), **stats})
    if args.plot:
        plot_fit(fit, args.plot)
    if args.json:
        d = fit.to_dict()
        d["model_file"] = str(out)
        if args.plot:
            d["plot"] = str(args.plot)
        print(json.dumps(d, indent=2))
    else:
        print(fit.summary())
        print(f"wrote {out}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def plot_fit(fit, path) -> None:
    """Distance along the track against time with the fitted model, and the residuals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax, axr) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    tt = np.linspace(fit.t[0], fit.t[-1], 600)
    ax.plot(fit.t, fit.along, ".", ms=3, color="tab:blue", label="track (along its line)")
    ax.plot(tt, fit.distance(tt), "-", color="tab:orange", lw=1.2, label="fitted two-phase model")
    m = fit.model
    t_switch = fit.t_kick + (1 - m.k_switch) * fit.v0 / -m.a_slide
    ax.axvline(fit.t_kick, color="k", ls=":", lw=0.8)
    ax.axvline(t_switch, color="tab:red", ls="--", lw=0.8, label="slide -> roll")
    ax.set_ylabel("distance from the kick (m)")
    ax.set_title(f"a_slide {m.a_slide:.2f}, a_roll {m.a_roll:.3f} m/s^2, k_switch {m.k_switch:.2f}, "
                 f"v0 {fit.v0:.2f} m/s, rmse {fit.rmse_m * 1000:.1f} mm", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    axr.plot(fit.t, fit.residuals * 1000, ".", ms=3, color="tab:blue")
    axr.set_ylabel("residual (mm)")
    axr.set_xlabel("t (s)")
    axr.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(str(path), dpi=110)
    plt.close(fig)
