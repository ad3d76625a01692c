"""The self-localiser on synthetic measurements from known trajectories (perception.landmark_synth)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception.field import get_field
from perception.landmark_synth import LandmarkSynth, SynthConfig, random_trajectory, synthetic_run
from perception.landmarks import FrameLandmarks, LinePoints
from perception.memory import OdometryDelta
from perception.percept import Percept
from perception.pose_belief import PoseBelief
from perception.self_localiser import LocaliserConfig, PosePrior, SelfLocaliser, _field_model, _nearest_on_lines
from perception.tracker import GoalMeasurement

DT = 1 / 30


def _angle(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _errors(h, pose) -> tuple[float, float]:
    return math.hypot(h.x - pose[0], h.y - pose[1]), abs(_angle(h.theta - pose[2]))


def _goal_hint(field, pose, sigma=0.3) -> PosePrior:
    g = field.goal_centre(1) - pose[:2]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return PosePrior.from_goal_hint((c * g[0] + s * g[1], -s * g[0] + c * g[1]), sigma)


@pytest.mark.parametrize("name", ["division_b", "challenge_2021"])
def test_known_start_is_tracked_within_the_noise(name):
    field = get_field(name)
    run = list(synthetic_run(field, 240, seed=3))
    start = run[0][0]
    loc = SelfLocaliser(field)
    loc.reset(PosePrior.around(start[0], start[1], 0.2, start[2], 0.2), seed=1)
    pos, head, known = [], [], []
    for pose, lm, odo in run:
        b = loc.step(lm, odo, DT)
        e, h = _errors(b.best, pose)
        pos.append(e)
        head.append(h)
        known.append(b.known)
    assert np.mean(known[30:]) > 0.95
    assert np.median(pos[30:]) < 0.03 and np.percentile(pos[30:], 90) < 0.08
    assert np.median(np.degrees(head[30:])) < 1.0
    # The reported uncertainty is honest to within a factor of a few.
    assert 0.3 < np.median([loc.belief.best.position_sigma]) / max(np.median(pos[30:]), 1e-3) < 30


def test_goal_hint_picks_the_right_half_of_a_symmetric_field():
    field = get_field("division_b")
    run = list(synthetic_run(field, 150, seed=5))
    loc = SelfLocaliser(field)
    loc.reset(_goal_hint(field, run[0][0]), seed=2)
    for _, lm, odo in run:
        b = loc.step(lm, odo, DT)
    e, h = _errors(b.best, run[-1][0])
    assert b.known and b.best.weight > 0.95
    assert e < 0.05 and math.degrees(h) < 2.0


def _mirror_pair(b: PoseBelief):
    h0, h1 = b.hypotheses[:2]
    return h0, h1


@pytest.mark.parametrize("goals", [False, True])
def test_symmetric_field_with_no_prior_keeps_both_mirror_images(goals):
    """Lines (and goals: both look alike) cannot tell the halves of Division B apart: two hypotheses, half
    the weight each, 180 degrees apart at mirrored positions, one of them the true pose; not known."""
    field = get_field("division_b")
    loc = SelfLocaliser(field)
    loc.reset(PosePrior.unknown(), seed=4)
    run = list(synthetic_run(field, 600, seed=7, goals=goals))
    for _, lm, odo in run:
        b = loc.step(lm, odo, DT)
    pose = run[-1][0]
    h0, h1 = _mirror_pair(b)
    assert 0.4 < h0.weight < 0.6 and 0.4 < h1.weight < 0.6
    assert abs(abs(_angle(h0.theta - h1.theta)) - math.pi) < 0.05
    assert math.hypot(h0.x + h1.x, h0.y + h1.y) < 0.05
    assert min(_errors(h0, pose)[0], _errors(h1, pose)[0]) < 0.05
    assert not b.known


def test_half_field_has_no_mirror_ambiguity():
    field = get_field("challenge_2021")
    loc = SelfLocaliser(field)
    loc.reset(PosePrior.unknown(), seed=4)
    run = list(synthetic_run(field, 300, seed=8))
    for _, lm, odo in run:
        b = loc.step(lm, odo, DT)
    assert b.known and b.best.weight > 0.9 and _errors(b.best, run[-1][0])[0] < 0.05


def _kidnap_recovery(field, seed) -> float | None:
    """Track for 5 s, then carry the robot to another pose (no odometry of it): seconds until the pose (on
    Division B: the pose or its mirror image) is found again within 0.1 m, or None within 10 s."""
    rng = np.random.default_rng(seed)
    synth = LandmarkSynth(field)
    before = random_trajectory(field, 150, DT, rng)
    after = random_trajectory(field, 300, DT, rng)
    loc = SelfLocaliser(field)
    loc.reset(PosePrior.around(before[0][0], before[0][1], 0.1, before[0][2], 0.1), seed=0)
    for k in range(1, len(before)):
        loc.step(synth.frame(before[k], rng), synth.odometry(before[k - 1], before[k], rng), DT)
    assert _errors(loc.belief.best, before[-1])[0] < 0.1
    prev = after[0]
    for k, pose in enumerate(after):
        b = loc.step(synth.frame(pose, rng), synth.odometry(prev, pose, rng), DT)
        prev = pose
        signs = (1, -1) if field.goals == 2 else (1,)
        e = min(math.hypot(s * h.x - pose[0], s * h.y - pose[1]) for h in b.hypotheses[:2] for s in signs)
        if e < 0.1 and b.best.position_sigma < 0.25:
            return k * DT
    return None


@pytest.mark.parametrize("name", ["challenge_2021", "division_b"])
def test_kidnapped_robot_recovers(name):
    """Most kidnappings are recovered within 10 s (docs/self_localisation.md has the distribution)."""
    field = get_field(name)
    times = [_kidnap_recovery(field, seed) for seed in range(5)]
    assert sum(t is not None for t in times) >= 4, times


def test_a_wrong_lock_is_left_when_a_goal_shows_the_true_pose():
    """Started confidently a goal width (1 m) off the true pose, facing the goal: the two-post goal views make
    the filter draw particles at the poses they imply, and it moves to the true one."""
    field = get_field("division_b")
    start = np.array([2.0, -0.5, 0.0])
    rng = np.random.default_rng(0)
    synth = LandmarkSynth(field)
    traj = random_trajectory(field, 120, DT, rng, start=start, speed=0.3, turn_rate=0.2)
    loc = SelfLocaliser(field)
    loc.reset(PosePrior.around(start[0], start[1] + 1.0, 0.05, start[2], 0.02), seed=0)
    for k in range(1, len(traj)):
        b = loc.step(synth.frame(traj[k], rng), synth.odometry(traj[k - 1], traj[k], rng), DT)
    assert _errors(b.best, traj[-1])[0] < 0.1 and b.best.weight > 0.8


def test_the_shared_pitch_error_of_a_frame_is_estimated():
    """A per-frame camera pitch error moves all points of a frame along their lines of sight together; the
    refinement that estimates it tracks better than one that takes the points' errors as independent."""
    field = get_field("division_b")
    cfg = SynthConfig(pitch_jitter=math.radians(0.4))
    run = list(synthetic_run(field, 300, seed=3, config=cfg))
    pos, head = [], []
    for pitch in (0.0, math.radians(0.3)):
        loc = SelfLocaliser(field, LocaliserConfig(pitch_sigma=pitch))
        loc.reset(PosePrior.around(*run[0][0][:2], 0.1, run[0][0][2], 0.1), seed=0)
        errs = np.array([_errors(loc.step(lm, odo, DT).best, pose) for pose, lm, odo in run][30:])
        pos.append(np.percentile(errs[:, 0], 90))
        head.append(np.median(errs[:, 1]))
    assert head[1] < 0.8 * head[0] and pos[1] < 0.9 * pos[0], (head, pos)


def test_particle_filter_every_few_frames_tracks_as_well():
    field = get_field("division_b")
    run = list(synthetic_run(field, 200, seed=4))
    loc = SelfLocaliser(field, LocaliserConfig(particle_every=5))
    loc.reset(PosePrior.around(*run[0][0][:2], 0.1, run[0][0][2], 0.1), seed=0)
    errs = []
    for pose, lm, odo in run:
        errs.append(_errors(loc.step(lm, odo, DT).best, pose)[0])
    assert np.median(errs[30:]) < 0.05
    p, w = loc.particles  # moved by the odometry the filter has not used yet
    assert np.average(np.hypot(p[:, 0] - run[-1][0][0], p[:, 1] - run[-1][0][1]), weights=w) < 0.2


def test_false_points_and_goal_alternatives_do_not_break_tracking():
    field = get_field("division_b")
    cfg = SynthConfig(false_points=15.0, p_alternative=1.0)
    run = list(synthetic_run(field, 200, seed=9, config=cfg))
    loc = SelfLocaliser(field)
    loc.reset(_goal_hint(field, run[0][0]), seed=3)
    errs = []
    for pose, lm, odo in run:
        errs.append(_errors(loc.step(lm, odo, DT).best, pose)[0])
    assert np.median(errs[30:]) < 0.05


def test_same_seed_same_belief_other_seed_other_particles():
    field = get_field("challenge_2021")
    run = list(synthetic_run(field, 40, seed=1))
    out = []
    for seed in (5, 5, 6):
        loc = SelfLocaliser(field)
        loc.reset(PosePrior.unknown(), seed=seed)
        for _, lm, odo in run:
            loc.step(lm, odo, DT)
        out.append((loc.belief.best.pose, loc.particles[0]))
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])
    assert not np.array_equal(out[0][1], out[2][1])


def test_belief_and_particles_shapes():
    field = get_field("division_b")
    loc = SelfLocaliser(field, LocaliserConfig(n_particles=100, n_particles_global=200))
    assert loc.particles is None
    b = loc.reset(PosePrior.around(1.0, -1.0, 0.1, 0.5, 0.05), seed=0)
    assert b is loc.belief
    p, w = loc.particles
    assert p.shape == (100, 3) and w.shape == (100,) and abs(w.sum() - 1) < 1e-9
    assert abs(b.best.x - 1.0) < 0.05 and abs(b.best.y + 1.0) < 0.05 and abs(b.best.theta - 0.5) < 0.02
    b = loc.step(FrameLandmarks.empty(), OdometryDelta(0.1, 0.0, 0.0), DT)
    assert isinstance(b, PoseBelief) and abs(b.best.x - (1.0 + 0.1 * math.cos(0.5))) < 0.05
    ws = [h.weight for h in b.hypotheses]
    assert ws == sorted(ws, reverse=True) and abs(sum(ws) - 1) < 1e-9


def test_goal_hint_prior_lies_on_the_ring_inside_the_walls():
    field = get_field("division_b")
    loc = SelfLocaliser(field, LocaliserConfig(n_particles_global=500))
    loc.reset(PosePrior.from_goal_hint((2.0, 0.0), 0.05), seed=0)
    p, _ = loc.particles
    d = np.hypot(p[:, 0] - field.half_length, p[:, 1])
    assert np.all(np.abs(d - 2.0) < 0.3)
    assert np.all(field.inside_walls(p[:, :2]))
    # The goal is straight ahead of every particle.
    bearing = np.arctan2(-p[:, 1], field.half_length - p[:, 0])
    assert np.all(np.abs(np.arctan2(np.sin(bearing - p[:, 2]), np.cos(bearing - p[:, 2]))) < 0.15)


def test_likelihood_grid_matches_the_exact_distance():
    for name in ("division_b", "challenge_2021"):
        field = get_field(name)
        m = _field_model(field, 0.02)
        prim = (m.seg_a, m.seg_d, m.seg_n, m.radius, m.arc)
        q = np.array([[0.0, 0.0], [0.2, 0.1], [1.0, 1.0], [field.half_length - 0.5, 0.3]])
        exact = _nearest_on_lines(prim, q)[0]
        assert exact[0] == pytest.approx(0.0)  # the centre mark lies on the halfway line
        assert exact[1] == pytest.approx(0.1)  # nearest: the centre line y = 0
        ix = ((q[:, 0] - m.lo[0]) / m.cell).astype(int)
        iy = ((q[:, 1] - m.lo[1]) / m.cell).astype(int)
        assert np.allclose(m.dist[ix * m.shape[1] + iy], exact, atol=0.02)


def test_one_post_goal_is_used():
    """With only one post and no lines, the pose is constrained to where that post is seen from."""
    field = get_field("challenge_2021")
    loc = SelfLocaliser(field)
    pose = np.array([1.5, 0.5, 0.2])
    loc.reset(PosePrior.around(pose[0], pose[1], 0.5, pose[2], 0.5), seed=0)
    post = field.goal_posts(1)[0] - pose[:2]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    rel = (c * post[0] + s * post[1], -s * post[0] + c * post[1])
    g = GoalMeasurement(post_left=Percept(rel[0], rel[1], cov=np.eye(2) * 0.02 ** 2))
    for _ in range(30):
        b = loc.step(FrameLandmarks(LinePoints.empty(), (g,)), OdometryDelta(), DT)
    p, w = loc.particles
    seen = np.stack([field.goal_posts(1)[0] - p[:, :2]], 0)[0]
    pred_x = np.cos(p[:, 2]) * seen[:, 0] + np.sin(p[:, 2]) * seen[:, 1]
    pred_y = -np.sin(p[:, 2]) * seen[:, 0] + np.cos(p[:, 2]) * seen[:, 1]
    assert np.average(np.hypot(pred_x - rel[0], pred_y - rel[1]), weights=w) < 0.15
    spread = np.sqrt(np.average((p[:, 0] - np.average(p[:, 0], weights=w)) ** 2
                                + (p[:, 1] - np.average(p[:, 1], weights=w)) ** 2, weights=w))
    assert spread > 0.1  # one post alone does not fix the pose: the particles stay spread around it
    assert isinstance(b, PoseBelief)


@pytest.mark.parametrize("odometry,match", [
    (OdometryDelta(float("nan"), 0.0, 0.0), "odometry must be finite"),
    ((0.1, 0.0, 0.0), "odometry must be an OdometryDelta"),
])
def test_bad_odometry_is_refused(odometry, match):
    loc = SelfLocaliser(get_field("challenge_2021"))
    loc.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        loc.step(FrameLandmarks.empty(), odometry, DT)


def test_bad_input_is_refused_with_one_line():
    loc = SelfLocaliser(get_field("challenge_2021"))
    with pytest.raises(RuntimeError, match="before reset"):
        loc.step(FrameLandmarks.empty(), OdometryDelta(), DT)
    loc.reset(seed=0)
    with pytest.raises(ValueError, match="landmarks must be a FrameLandmarks"):
        loc.step(LinePoints.empty(), OdometryDelta(), DT)
    with pytest.raises(ValueError, match="dt must be"):
        loc.step(FrameLandmarks.empty(), OdometryDelta(), -1.0)
    with pytest.raises(ValueError, match="dt must be"):
        loc.step(FrameLandmarks.empty(), OdometryDelta(), float("inf"))
    with pytest.raises(ValueError, match="prior must be a PosePrior"):
        loc.reset("unknown")
    with pytest.raises(ValueError, match="3 points but 2 covariances"):
        LinePoints(np.zeros((3, 2)), np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="config must be a LocaliserConfig"):
        SelfLocaliser(get_field("division_b"), {"n_particles": 3})
    with pytest.raises(ValueError, match="unknown field"):
        SelfLocaliser("no_such_field")


@pytest.mark.parametrize("kwargs,match", [
    ({"n_particles": 0}, "n_particles must be an integer >= 1"),
    ({"n_particles": 2.5}, "n_particles must be an integer"),
    ({"line_outlier": 1.5}, "line_outlier must be in"),
    ({"grid_cell": 0.0}, "grid_cell must be > 0"),
    ({"odom_trans_noise": float("nan")}, "odom_trans_noise must be a finite number"),
    ({"alpha_slow": 0.5, "alpha_fast": 0.1}, "alpha_slow must be smaller"),
    ({"refine": 1}, "refine must be a bool"),
])
def test_bad_config_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LocaliserConfig(**kwargs)


def test_bad_priors_are_refused():
    with pytest.raises(ValueError, match="sigma"):
        PosePrior.around(0.0, 0.0, -1.0)
    with pytest.raises(ValueError, match="finite"):
        PosePrior.around(float("nan"), 0.0, 0.1)
    with pytest.raises(ValueError, match="2 numbers"):
        PosePrior.from_goal_hint((1.0, 2.0, 3.0), 0.2)
    with pytest.raises(ValueError, match="kind"):
        PosePrior("somewhere")
    loc = SelfLocaliser(get_field("challenge_2021"))
    with pytest.raises(ValueError, match="no pose inside the walls"):
        loc.reset(PosePrior.around(50.0, 50.0, 0.01), seed=0)
    # a goal hint farther than any pose inside the walls is from the goal: the search starts without a prior
    loc.reset(PosePrior.from_goal_hint((3.24, 6.0), 0.5), seed=0)
    assert loc._prior.kind == "unknown" and not loc.belief.known
    loc.step(FrameLandmarks.empty(), OdometryDelta(0.0, 0.0, 0.0), 1 / 30)


def test_within_prior_is_uniform_in_its_disk_with_any_heading():
    """The 2022 MoveToPoint start: the robot somewhere within 0.5 m of a seed, heading free."""
    field = get_field("division_b")
    loc = SelfLocaliser(field)
    loc.reset(PosePrior.within(1.0, -1.0, 0.5), seed=0)
    p, _ = loc.particles
    r = np.hypot(p[:, 0] - 1.0, p[:, 1] + 1.0)
    assert len(p) == LocaliserConfig().n_particles_global  # a search in heading: the global count
    assert r.max() <= 0.5 and abs(np.mean(r <= 0.25) - 0.25) < 0.05  # uniform in area, not a Gaussian
    assert abs(np.mean(np.cos(p[:, 2]))) < 0.1 and abs(np.mean(np.sin(p[:, 2]))) < 0.1
    # The mirror image of the disk (round the centre mark) lies outside it: no hypothesis on the other half.
    assert all(h.x > 0 and h.y < 0 for h in loc.belief.hypotheses)
    with pytest.raises(ValueError, match="sigma"):
        PosePrior.within(0.0, 0.0, -0.5)


def _recovery_from_a_look_alike(config: LocaliserConfig, seed: int) -> tuple[bool, float | None]:
    """A MoveToPoint 2022 start on Division B (``PosePrior.within`` a seed), turning in place: the first 1.5 s
    show the frames of a look-alike pose 0.6 m away and turned by 90 degrees (both in the seed's disk), so the
    filter locks onto it; then the true pose's frames. (known on the look-alike, seconds until the belief is
    known within 0.1 m of the true pose, or None within 8 s)."""
    field = get_field("division_b")
    rng = np.random.default_rng(seed)
    synth = LandmarkSynth(field)
    true, wrong = np.array([1.3, -1.6, 0.3]), np.array([1.6, -1.1, 0.3 + math.pi / 2])
    seed_xy = 0.5 * (true[:2] + wrong[:2])
    loc = SelfLocaliser(field, config)
    loc.reset(PosePrior.within(seed_xy[0], seed_xy[1], 0.5), seed=seed)
    turn = np.array([0.0, 0.0, 1.0 * DT])
    locked = False
    for k in range(45 + 240):
        seen = (wrong if k < 45 else true) + k * turn
        b = loc.step(synth.frame(seen, rng), OdometryDelta(0.0, 0.0, turn[2]), DT)
        if k == 44:
            locked = b.known and math.hypot(b.best.x - wrong[0], b.best.y - wrong[1]) < 0.1
        elif k >= 45 and b.known and math.hypot(b.best.x - true[0], b.best.y - true[1]) < 0.1:
            return locked, (k - 45) * DT
    return locked, None


def test_a_wrong_lock_inside_the_start_disk_is_left_quickly():
    """Fresh particles come from the start prior carried by the odometry (``prior_inject``) and the long
    likelihood average restarts at the lock (``rebase_on_lock``): the true pose is found again within about a
    second. Without either (the filter before) it took about 5 s, the time the policy drives the wrong way."""
    found = []
    for seed in range(8):
        locked, t = _recovery_from_a_look_alike(LocaliserConfig(), seed)
        assert locked and t is not None and t < 2.0, (seed, t)
        found.append(t)
    assert np.median(found) <= 1.0, found
    old = [_recovery_from_a_look_alike(LocaliserConfig(prior_inject=0.0, rebase_on_lock=False), s)[1] for s in range(2)]
    assert all(t is None or t > 2.0 for t in old), old


def _recovery_after_a_goal_hint(config: LocaliserConfig, seed: int) -> tuple[bool, float | None]:
    """MoveToPoint 2020 on Division B, perception seed 10 (docs/self_localisation.md): a goal hint, and a
    look-alike pose that the hint cannot tell from the true one (the true pose turned by 90 degrees about the
    target goal's centre sees that goal at the same place); the first 1.5 s of the turn in place show the
    look-alike's frames, so the filter locks onto it, then the true pose's. (known on the look-alike, seconds
    until the belief is known within 0.1 m of the true pose, or None within 8 s)."""
    field = get_field("division_b")
    rng = np.random.default_rng(seed)
    synth = LandmarkSynth(field)
    true = np.array([2.88, -0.24, math.radians(-57.0)])
    goal = field.goal_centre(1)
    wrong = np.array([goal[0] + true[1] - goal[1], goal[1] - true[0] + goal[0], true[2] - math.pi / 2])
    loc = SelfLocaliser(field, config)
    loc.reset(_goal_hint(field, true, 0.5), seed=seed)
    turn = np.array([0.0, 0.0, 1.0 * DT])
    locked = False
    for k in range(45 + 240):
        seen = (wrong if k < 45 else true) + k * turn
        b = loc.step(synth.frame(seen, rng), OdometryDelta(0.0, 0.0, turn[2]) if k else OdometryDelta(), DT if k else 0.0)
        if k == 44:
            locked = b.known and math.hypot(b.best.x - wrong[0], b.best.y - wrong[1]) < 0.1
        elif k >= 45 and b.known and _errors(b.best, true + k * turn)[0] < 0.1:
            return locked, (k - 45) * DT
    return locked, None


def test_a_wrong_lock_after_a_goal_hint_is_left_quickly():
    """``rebase_hint_share`` 1 (MoveToPoint's localiser, ``ssl_blackout_env.pose_source.make_localiser``): after a
    goal hint on a two-goal field the long likelihood average restarts at the lock, so the lock onto the
    look-alike is left within about a second (0.2-1.0 s in these runs); with the long average left at the spread
    start's likelihood (the default, and before for every task) it took 2.3-6.2 s, the time the policy drives
    the wrong way."""
    found = []
    for seed in range(8):
        locked, t = _recovery_after_a_goal_hint(LocaliserConfig(rebase_hint_share=1.0), seed)
        assert locked and t is not None and t < 1.5, (seed, t)
        found.append(t)
    assert np.median(found) <= 1.0, found
    old = [_recovery_after_a_goal_hint(LocaliserConfig(), s)[1] for s in range(4)]
    assert all(t is None or t > 2.0 for t in old), old


def test_move_to_point_localiser_leaves_a_lock_after_a_goal_hint():
    """The env's MoveToPoint localiser restarts the long average after a goal hint (the ball tasks' do not)."""
    from policies.benchmark import make_env
    from ssl_blackout_env.pose_source import make_localiser

    for task, share in (("move_to_point", 1.0), ("grab_ball", 0.0)):
        env = make_env(task, "state", "division_b", rules="2020")
        assert make_localiser(env.unwrapped).config.rebase_hint_share == share
        env.close()
