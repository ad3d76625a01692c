"""Property tests (hypothesis) for the camera model: projection and back-projection invert each other
for any plausible calibrated camera and mount, and projection agrees with cv2.projectPoints.

Round trips are asserted for points inside 95 % of the distortion's fold radius: right at the fold the
polynomial is flat, so two rays a hair apart reach the same pixel and the inverse is ill-conditioned
(hypothesis found a far floor point at r = 0.833 with the fold at 0.835 coming back 0.6 m short)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

pytest.importorskip("hypothesis", reason="property tests need hypothesis (the dev extra)")

from hypothesis import assume, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from perception.camera import CameraModel, CameraMount  # noqa: E402


@st.composite
def cameras(draw, distortion: bool = True) -> CameraModel:
    w = draw(st.sampled_from([320, 640, 1280]))
    h = w * 3 // 4
    f = draw(st.floats(0.5, 2.0)) * w
    fy = f * draw(st.floats(0.95, 1.05))
    cx = w / 2 + draw(st.floats(-0.1, 0.1)) * w
    cy = h / 2 + draw(st.floats(-0.1, 0.1)) * h
    K = np.array([[f, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    dist = np.zeros(5)
    if distortion:
        dist = np.array([
            draw(st.floats(-0.35, 0.35)), draw(st.floats(-0.15, 0.15)),
            draw(st.floats(-0.005, 0.005)), draw(st.floats(-0.005, 0.005)), draw(st.floats(-0.05, 0.05)),
        ])
    mount = CameraMount(
        offset_x=draw(st.floats(-0.1, 0.1)), offset_y=draw(st.floats(-0.05, 0.05)),
        height=draw(st.floats(0.05, 0.6)), pitch=math.radians(draw(st.floats(0.0, 60.0))),
        roll=math.radians(draw(st.floats(-3.0, 3.0))), yaw=math.radians(draw(st.floats(-10.0, 10.0))),
    )
    return CameraModel(K=K, dist=dist, width=w, height=h, mount=mount)


fractions = st.floats(0.02, 0.98)


def _inside_fold(cam: CameraModel, point: np.ndarray) -> bool:
    pc = cam.robot_to_camera(point)
    return bool(pc[2] > 0 and (pc[0] ** 2 + pc[1] ** 2) / pc[2] ** 2 < 0.95**2 * cam._r_fold2)


@settings(max_examples=200, deadline=None, derandomize=True)  # fixed examples: CI never flakes
@given(cam=cameras(), fu=fractions, fv=fractions, depth=st.floats(0.05, 20.0))
def test_pixel_ray_pixel_round_trip(cam, fu, fv, depth):
    px = np.array([fu * (cam.width - 1), fv * (cam.height - 1)])
    ray = cam.pixel_rays(px)  # robot frame, camera-frame z component = 1
    point = cam.centre_robot + depth * ray
    assume(bool(cam.in_view(point)) and _inside_fold(cam, point))
    np.testing.assert_allclose(cam.project(point), px, atol=1e-6)


@settings(max_examples=200, deadline=None, derandomize=True)  # fixed examples: CI never flakes
@given(cam=cameras(), fx=st.floats(0.05, 6.0), fy=st.floats(-3.0, 3.0), z=st.sampled_from([0.0, 0.0215]))
def test_floor_point_pixel_floor_round_trip(cam, fx, fy, z):
    point = np.array([cam.centre_robot[0] + fx, fy, z])
    assume(bool(cam.in_view(point)) and cam.robot_to_camera(point)[2] > 0.02 and _inside_fold(cam, point))
    back = cam.pixel_to_plane(cam.project(point), z)
    np.testing.assert_allclose(back, point, atol=1e-6 * (1 + np.linalg.norm(point - cam.centre_robot)))


@settings(max_examples=200, deadline=None, derandomize=True)  # fixed examples: CI never flakes
@given(cam=cameras(), pts=st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(0.1, 10)), min_size=1, max_size=8))
def test_projection_matches_cv2(cam, pts):
    p = np.asarray(pts, dtype=float)
    xn = np.hypot(p[:, 0], p[:, 1]) / p[:, 2]
    assume(bool(np.all(xn * xn < cam._r_fold2)))
    ours = cam.project_camera(p)
    ref, _ = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.dist)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), rtol=1e-9, atol=1e-6)


def test_pixel_beyond_the_lens_range_has_no_ray():
    """The case hypothesis found: with k2 = -0.14 and f = w / 2 the distorted radius peaks at ~0.876, so
    the corner pixel (79.75, 7.47) (radius 0.877) is the image of no ray; it used to get a wrong one."""
    cam = CameraModel(
        K=np.array([[160.0, 0.0, 160.0], [0.0, 156.25, 120.0], [0.0, 0.0, 1.0]]),
        dist=np.array([0.0, -0.140625, 0.0, 0.0, 0.0]), width=320, height=240,
        mount=CameraMount(offset_x=0.0, offset_y=0.0, height=0.2, pitch=0.3, roll=0.0, yaw=0.0),
    )
    assert np.all(np.isnan(cam.pixel_rays(np.array([79.75, 7.46875]))[:2]))
    inner = np.array([120.0, 60.0])
    np.testing.assert_allclose(cam.project(cam.centre_robot + 2.0 * cam.pixel_rays(inner)), inner, atol=1e-6)
