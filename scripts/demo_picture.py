"""One picture of ``ssl-blackout demo --view both``: the frame after ``--steps`` control steps of one demo
episode (the true-state controller drives, the observation mode's self-localiser runs), scaled, as a PNG.

    python scripts/demo_picture.py --task score_empty_goal --seed 3 --steps 60 --out docs/images/demo_view_both.png

Prints the belief's caption of that frame (its error against the truth).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    import cv2
    import gymnasium as gym
    import imageio.v2 as imageio

    import ssl_blackout_env  # noqa: F401  (registers the ids)
    from ssl_blackout_env import ENV_IDS
    from ssl_blackout_env.demo_cli import OBS_MODES, TrueStateController
    from ssl_blackout_env.demo_views import VIEWS, DemoViews, belief_caption, localisation_of

    ids = {t: eid for eid, t in ENV_IDS.items()}
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", choices=sorted(ids), default="score_empty_goal")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--field", default=None)
    p.add_argument("--view", choices=VIEWS, default="both")
    p.add_argument("--obs-mode", choices=OBS_MODES, default="state")
    p.add_argument("--scale", type=float, default=0.6)
    p.add_argument("--out", type=Path, default=Path("docs/images/demo_view_both.png"))
    a = p.parse_args(argv)
    kwargs = {"field": a.field} if a.field else {}
    if a.obs_mode == "perception":
        kwargs["obs_options"] = {"model": "ground_truth"}
    env = gym.make(ids[a.task], obs_mode=a.obs_mode, **kwargs)
    views = DemoViews(env, a.view)
    env.reset(seed=a.seed)
    ctrl = TrueStateController()
    for _ in range(a.steps):
        _, _, terminated, truncated, _ = env.step(ctrl.action(env))
        if terminated or truncated:
            break
    img = views.frame()
    u = env.unwrapped
    belief = localisation_of(u.observation_type)[0]
    print(f"{a.task} seed {a.seed}, step {u.step_count}: {belief_caption(belief, u.scene().ego, u.task.target_side)}")
    size = (round(img.shape[1] * a.scale), round(img.shape[0] * a.scale))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(a.out, cv2.resize(img, size, interpolation=cv2.INTER_AREA))
    print(f"wrote {a.out} ({size[0]} x {size[1]})")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
