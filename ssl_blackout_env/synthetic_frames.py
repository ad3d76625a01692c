"""Rendered, labelled frames for training and evaluating the detector: random scenes through the onboard
renderer with domain randomisation. ``render_items`` is the ``perception.detector_train.SyntheticFrames``
source that ``ssl-blackout train detector`` and ``eval detector --synthetic`` pass to perception."""

from __future__ import annotations

import math
import sys
from typing import Iterable, Sequence

import numpy as np

from perception.camera import CameraModel
from perception.detector_train import Item
from perception.field import DIVISION_B
from ssl_blackout_env.onboard import GOAL_STYLES, DomainRandomization, OnboardRenderer, RenderConfig
from ssl_blackout_env.scene import Scene


def random_scene(rng: np.random.Generator, field_geometry=None):
    """A random Scene: ego somewhere on the field, mostly facing a goal, ball and 0..5 other robots around."""
    f = field_geometry or DIVISION_B
    hx, hy = f.length / 2, f.width / 2
    ego_xy = rng.uniform([-hx + 0.3, -hy + 0.3], [hx - 0.3, hy - 0.3])
    side = 1 if rng.random() < 0.5 else -1
    to_goal = math.atan2(-ego_xy[1], side * hx - ego_xy[0])
    theta = to_goal + rng.normal(0, 0.6) if rng.random() < 0.6 else rng.uniform(-math.pi, math.pi)
    heading = np.array([math.cos(theta), math.sin(theta)])
    # Ball mostly in front of the camera, 0.15..4 m away, sometimes anywhere on the field.
    if rng.random() < 0.85:
        d = math.exp(rng.uniform(math.log(0.15), math.log(4.0)))
        a = theta + rng.uniform(-0.6, 0.6)
        ball_xy = ego_xy + d * np.array([math.cos(a), math.sin(a)])
    else:
        ball_xy = rng.uniform([-hx, -hy], [hx, hy])
    ball_xy = np.clip(ball_xy, [-hx - 0.2, -hy - 0.2], [hx + 0.2, hy + 0.2])
    robots = []
    for _ in range(int(rng.integers(0, 6))):
        for _try in range(10):
            if rng.random() < 0.7:
                d = math.exp(rng.uniform(math.log(0.3), math.log(5.0)))
                a = theta + rng.uniform(-0.7, 0.7)
                xy = ego_xy + d * np.array([math.cos(a), math.sin(a)])
            else:
                xy = rng.uniform([-hx, -hy], [hx, hy])
            others = [ego_xy, ball_xy] + [r[:2] for r in robots]
            if all(np.linalg.norm(xy - o) > 0.2 for o in others) and abs(xy[0]) < hx + 0.2 and abs(xy[1]) < hy + 0.2:
                robots.append(np.array([xy[0], xy[1], rng.uniform(-math.pi, math.pi)]))
                break
    del heading
    return Scene(ego=np.array([ego_xy[0], ego_xy[1], theta]), ball=np.array([ball_xy[0], ball_xy[1], 0.0215]),
                 robots=tuple(robots), target_side=side, field=f)


MIN_VISIBLE_FRACTION = 0.2  # rendered objects less visible than this (occluded / cut off) are not labelled


def render_items(n: int, seed: int | Sequence[int], progress: bool = False) -> list[Item]:
    """``n`` synthetic 640x480 frames from ``ssl_blackout_env.onboard.OnboardRenderer`` with the default
    ``CameraModel``, domain randomisation on and the goal style drawn per frame; objects whose
    ``visible_fraction`` is below MIN_VISIBLE_FRACTION are dropped from the labels. Deterministic in ``seed``."""
    camera = CameraModel()
    renderers = [OnboardRenderer(camera, RenderConfig(goal_style=g, randomization=DomainRandomization()))
                 for g in GOAL_STYLES]
    rng = np.random.default_rng(seed)
    items = []
    it: Iterable[int] = range(n)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="render", unit="frame", file=sys.stdout, mininterval=10)
    for _ in it:
        renderer = renderers[int(rng.integers(len(renderers)))]
        frame, gt = renderer.render(random_scene(rng), rng)
        gt = [g for g in gt if g.visible_fraction >= MIN_VISIBLE_FRACTION]
        boxes = np.array([g.box for g in gt], np.float64).reshape(-1, 4).clip(0, None)
        classes = np.array([int(g.cls) for g in gt], np.int64)
        if boxes.size:
            keep = (boxes[:, 2] - boxes[:, 0] >= 2) & (boxes[:, 3] - boxes[:, 1] >= 2)
            boxes, classes = boxes[keep], classes[keep]
        items.append(Item(np.ascontiguousarray(frame), boxes, classes, "synthetic"))
    return items


__all__ = ["MIN_VISIBLE_FRACTION", "random_scene", "render_items"]
