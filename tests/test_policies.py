"""Scripted state machines (hand-made observations and seeded episodes), the pose from the observation's
belief, the ONNX runner and the SB3 -> ONNX export."""

from __future__ import annotations

import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import ssl_blackout_env  # noqa: F401  (registers the env ids)
from perception.action import RobotCommand
from perception.field import CHALLENGE_2021, DIVISION_B, FieldGeometry
from perception.observation import OBS_SIZE, Proprioception, decode, encode
from perception.percept import Percept
from perception.pose_belief import PoseBelief, PoseHypothesis
from policies.benchmark import ENV_IDS
from policies.scripted import ScriptedParams, State, canonical_task, make_scripted_policy
from policies.scripted.carry import Carry
from policies.scripted.geometry import Pose2D, open_gaps
from policies.scripted.params import ApproachParams, CarryParams, EstimatorParams, MotionParams, ShieldParams
from policies.scripted.shield import Shield

FIELD = DIVISION_B
LAB_4X3 = FieldGeometry(name="lab_4x3", length=4.0, width=3.0, goal_width=0.7, defense_width=2.0, defense_depth=0.8)
"""A small two-goal field (challenge_2021's sizes before it became the half field): it has an own defense area."""


def _belief(pose: Pose2D | None, sigma: float = 0.01, known: bool = True) -> PoseBelief | None:
    """The localiser's belief: ``pose`` (attack frame) with a position std ``sigma`` (m)."""
    if pose is None:
        return None
    cov = np.diag([sigma**2 / 2, sigma**2 / 2, (0.5 * sigma) ** 2])
    return PoseBelief((PoseHypothesis(pose.x, pose.y, pose.theta, cov),), known=known)


def _obs(time_left: float = 60.0, sensor: bool = False, omega: float = 0.0, pose: Pose2D | None = None,
         sigma: float = 0.01, known: bool = True, **slots: tuple) -> np.ndarray:
    """An observation with the given slots (name=(x, y) visible now, or (x, y, visible, age)) and the pose
    belief ``pose`` (None: no hypothesis) with the std ``sigma``, ``known`` or not."""
    percepts = {}
    for name, value in slots.items():
        x, y = value[0], value[1]
        visible = value[2] if len(value) > 2 else True
        age = value[3] if len(value) > 3 else 0.0
        percepts[name] = Percept(x, y, cov=np.eye(2) * 1e-6, visible=visible, age=age)
    return encode(percepts, Proprioception(omega=omega, ball_sensor=sensor, time_left=time_left),
                  _belief(pose, sigma, known))


def _goal_slots(pose: Pose2D, field=FIELD) -> dict[str, tuple[float, float]]:
    """Target goal points (attack frame) seen from ``pose``."""
    g = field.goal_width / 2
    pts = {"goal_centre": (field.half_length, 0.0), "goal_post_left": (field.half_length, g),
           "goal_post_right": (field.half_length, -g)}
    return {k: tuple(pose.to_local(v)) for k, v in pts.items()}


def decode_slots(obs: np.ndarray):
    return decode(obs)[0]


def _run(policy, observations):
    action = None
    for obs in observations:
        action = policy(obs)
    return action


def _see(policy, obs, frames: int = 2):
    """Feed the same observation ``frames`` times (a new ball counts after two agreeing detections)."""
    return _run(policy, [obs] * frames)


# ------------------------------------------------------------------------------------------- tasks
def test_canonical_task_names():
    assert canonical_task("SSLBlackout/GrabBall-v0") == "grab_ball"
    assert canonical_task("score_defended_goal") == "defended_goal"
    with pytest.raises(ValueError, match="unknown task"):
        canonical_task("juggle")


def test_params_validation():
    with pytest.raises(ValueError, match="kick_fraction"):
        ScriptedParams(field=FIELD, carry=CarryParams(kick_fraction=0.0))
    with pytest.raises(ValueError, match="hold_omega"):
        ScriptedParams(field=FIELD, motion=MotionParams(hold_omega=10.0))
    with pytest.raises(ValueError, match="non-negative"):
        ScriptedParams(field=FIELD, approach=ApproachParams(approach_speed=float("nan")))
    with pytest.raises(ValueError, match=r"EstimatorParams\.camera_hfov"):
        EstimatorParams(camera_hfov=4.0)
    with pytest.raises(ValueError, match=r"ScriptedParams\.search must be a SearchParams"):
        ScriptedParams(field=FIELD, search=MotionParams())
    with pytest.raises(TypeError, match="field"):
        ScriptedParams()  # no default field: it would plan against another field's lines
    with pytest.raises(ValueError, match="FieldGeometry"):
        ScriptedParams(field="division_b")


def test_the_defense_area_barrier_limits_only_the_velocity_towards_it_and_the_lines_have_none():
    """Localised 0.3 m before the target defense area's barrier (the area grown by the robot radius), facing
    it: the speed towards it is at most barrier_gain x (clearance - barrier_margin); along it, untouched. The
    field lines have no barrier (the rules let the robot go anywhere within the walls)."""
    p = ScriptedParams(field=FIELD)
    s = p.shield
    x = FIELD.half_length - FIELD.defense_depth - p.robot.radius - 0.3
    estimate = SimpleNamespace(pose=Pose2D(x, 0.0, 0.0), pose_estimate=None, pose_sigma=0.0)
    at_line = SimpleNamespace(pose=Pose2D(FIELD.half_length - 0.05, FIELD.half_width - 0.05, 0.0),
                              pose_estimate=None, pose_sigma=0.0)
    for scoring in (False, True):
        assert Shield(p, scoring, at_line).limit(RobotCommand(vx=2.0, vy=2.0))[1] is False
    shield = Shield(p, True, estimate)
    cmd, changed = shield.limit(RobotCommand(vx=2.0, vy=1.0))
    assert changed and cmd.vx == pytest.approx(s.barrier_gain * (0.3 - s.barrier_margin)) and cmd.vy == pytest.approx(1.0)
    assert shield.limit(RobotCommand(vx=-2.0))[1] is False  # away from the area
    estimate.pose_sigma = 0.1  # an uncertain pose keeps farther off
    assert shield.limit(RobotCommand(vx=2.0))[0].vx == pytest.approx(s.barrier_gain * (0.2 - s.barrier_margin))
    shield.relax()  # stuck: margins relaxed, the uncertainty ignored
    assert shield.limit(RobotCommand(vx=2.0))[0].vx == pytest.approx(s.barrier_gain * (0.3 - s.relaxed_margin))


# ------------------------------------------------------------------------------------------- state machine
def test_search_turns_in_place_when_nothing_is_known():
    policy = make_scripted_policy("grab_ball", ScriptedParams(field=FIELD))
    action = policy(_obs())
    assert policy.state is State.SEARCH
    assert action.dtype == np.float32 and action.shape == (5,)
    assert action[0] == 0 and action[1] == 0 and abs(action[2]) > 0.3


def test_explores_after_a_full_turn_without_the_ball():
    p = ScriptedParams(field=FIELD)
    policy = make_scripted_policy("grab_ball", p)
    dt = 1 / 30
    n = int(math.ceil(p.search.search_turn / (p.search.search_omega * dt))) + 2
    for i in range(n):
        action = policy(_obs(time_left=60 - i * dt, omega=p.search.search_omega))
    assert policy.state is State.EXPLORE
    assert policy.info["last_transition"][:2] == ("search", "explore")
    assert action[0] > 0  # drives off (the first star leg is straight ahead)


def test_approach_drives_at_a_visible_ball_and_slows_down_near_it():
    far = make_scripted_policy("grab_ball", ScriptedParams(field=FIELD))
    a_far = _see(far, _obs(ball=(2.0, 0.0)))
    assert far.state is State.APPROACH
    near = make_scripted_policy("grab_ball", ScriptedParams(field=FIELD))
    a_near = _see(near, _obs(ball=(0.5, 0.0)))
    assert a_far[0] > a_near[0] > 0
    assert abs(a_far[1]) < 1e-6 and abs(a_far[2]) < 1e-6


def test_approach_turns_towards_a_ball_on_the_left():
    policy = make_scripted_policy("grab_ball", ScriptedParams(field=FIELD))
    action = _see(policy, _obs(ball=(1.0, 1.0)))
    assert action[2] > 0 and action[1] > 0


def test_capture_with_the_dribbler_then_hold_still():
    p = ScriptedParams(field=FIELD)
    policy = make_scripted_policy("grab_ball", p)
    close = p.ball_offset + 0.5 * p.approach.capture_distance
    action = _see(policy, _obs(ball=(close, 0.0)))
    assert policy.state is State.CAPTURE
    assert action[3] > 0 and action[0] > 0
    dt = 1 / 30
    t = 60.0
    for _ in range(int(p.approach.secure_time / dt) + 3):
        t -= dt
        action = policy(_obs(time_left=t, sensor=True, ball=(p.ball_offset, 0.0, False, 0.1)))
    assert policy.state is State.HOLD
    assert action[3] > 0 and np.allclose(action[:3], 0.0)
    assert policy.info["last_transition"][:2] == ("capture", "hold")


def test_losing_the_ball_goes_back_to_approach():
    p = ScriptedParams(field=FIELD)
    policy = make_scripted_policy("grab_ball", p)
    t = 60.0
    for _ in range(12):
        t -= 1 / 30
        policy(_obs(time_left=t, sensor=True, ball=(p.ball_offset, 0.0, False, 0.1)))
    assert policy.state is State.HOLD
    _see(policy, _obs(time_left=t - 1 / 30, sensor=False, ball=(0.4, 0.0)))
    assert policy.state is State.APPROACH


def _holding(policy, pose: Pose2D, steps: int = 12, field=FIELD, **extra):
    p = policy.params
    t = 60.0
    action = None
    for _ in range(steps):
        t -= 1 / 30
        action = policy(_obs(time_left=t, sensor=True, ball=(p.ball_offset, 0.0, False, 0.1), pose=pose,
                             **_goal_slots(pose, field), **extra))
    return action


def test_kicks_when_aligned_with_the_goal():
    policy = make_scripted_policy("empty_goal", ScriptedParams(field=FIELD))
    pose = Pose2D(FIELD.half_length - 2.0, 0.0, 0.0)  # 2 m in front of the goal, facing it
    kicked = False
    t = 60.0
    p = policy.params
    for _ in range(40):
        t -= 1 / 30
        action = policy(_obs(time_left=t, sensor=True, ball=(p.ball_offset, 0.0, False, 0.1), pose=pose,
                             **_goal_slots(pose)))
        if action[4] > 0:
            kicked = True
            break
    assert kicked
    assert policy.state is State.KICK
    assert action[4] == pytest.approx(1.0)


def test_turns_towards_a_goal_on_the_left_before_kicking():
    policy = make_scripted_policy("empty_goal", ScriptedParams(field=FIELD))
    pose = Pose2D(FIELD.half_length - 2.0, -0.5, -math.pi / 2)  # goal to the robot's left
    action = _holding(policy, pose)
    assert policy.state is State.CARRY
    assert action[2] > 0 and action[4] < 0
    # Turning about the ball: the centre moves sideways opposite to the turn.
    assert action[1] < 0


def test_holding_without_the_goal_turns_in_place_to_look_for_it():
    p = ScriptedParams(field=FIELD)
    policy = make_scripted_policy("empty_goal", p)
    t = 60.0
    for _ in range(12):
        t -= 1 / 30
        action = policy(_obs(time_left=t, sensor=True, ball=(p.ball_offset, 0.0, False, 0.1)))
    assert policy.state is State.SEARCH
    assert action[3] > 0 and abs(action[2]) > 0 and action[0] == 0 and action[1] == 0
    assert abs(action[2]) * p.limits.max_angular_speed <= p.motion.hold_omega + 1e-6


def test_defended_goal_aims_at_the_wider_gap():
    # Defender just right of the goal centre: the wider gap is on the left.
    f = FIELD
    pose = Pose2D(f.half_length - 2.0, 0.0, 0.0)
    defender = (f.half_length - 0.5, -0.15)
    policy = make_scripted_policy("defended_goal", ScriptedParams(field=FIELD))
    _holding(policy, pose, robot=tuple(pose.to_local(defender)))
    assert policy.state is State.CARRY
    aim = policy.info["aim"]
    assert aim["error"] > 0  # the aim point is to the left of straight ahead (the goal centre)


def _facing_the_defense_area():
    """An empty_goal policy localised 0.3 m in front of the target defense area, facing it (ball just
    inside it), and its own action."""
    f = FIELD
    pose = Pose2D(f.half_length - f.defense_depth - 0.3, 0.0, 0.0)
    policy = make_scripted_policy("empty_goal", ScriptedParams(field=FIELD))
    obs = _obs(ball=(0.6, 0.0), pose=pose, **_goal_slots(pose))
    for _ in range(3):
        own = policy(obs)
    assert policy.info["pose"] is not None
    return policy, own


def test_defense_area_barrier_stops_the_robot_in_front_of_it():
    # Localised 0.3 m in front of the target defense area, ball just inside it: the robot must not drive in.
    policy, action = _facing_the_defense_area()
    assert action[0] * policy.params.limits.max_speed <= policy.params.shield.barrier_gain * 0.3 + 1e-6


def test_rejects_wrong_observation_shape():
    policy = make_scripted_policy("grab_ball", ScriptedParams(field=FIELD))
    with pytest.raises(ValueError, match="shape"):
        policy(np.zeros(OBS_SIZE + 1, dtype=np.float32))


def test_a_single_detection_is_not_trusted():
    # A false positive is one frame at a random spot: the robot keeps searching.
    policy = make_scripted_policy("grab_ball", ScriptedParams(field=FIELD))
    policy(_obs(ball=(1.5, 0.3)))
    assert policy.state is State.SEARCH
    policy(_obs(time_left=60 - 1 / 30))
    assert policy.state is State.SEARCH


def test_reset_clears_the_state():
    policy = make_scripted_policy("grab_ball", ScriptedParams(field=FIELD))
    _see(policy, _obs(ball=(1.0, 0.0)))
    assert policy.state is State.APPROACH
    policy.reset()
    assert policy.state is State.SEARCH and policy.info["last_transition"] is None



# ------------------------------------------------------------------------------------------- geometry
def test_open_gaps_split_by_the_defender():
    posts = ((4.5, 0.5), (4.5, -0.5))
    full = open_gaps(posts, None, (2.5, 0.0), 0.0615, 0.1415)
    assert len(full) == 1 and full[0][0] < 0 < full[0][1]
    split = open_gaps(posts, (4.0, -0.1), (2.5, 0.0), 0.0615, 0.1415)
    assert len(split) == 2
    widths = [b - a for a, b in split]
    assert split[int(np.argmax(widths))][0] > 0  # the wider gap is on the left of the defender
    assert open_gaps(posts, (4.0, 0.0), (-4.0, 0.0), 0.0615, 0.7115) == []
    assert open_gaps(((4.5, 0.05), (4.5, -0.05)), None, (0.0, 0.0), 0.0615, 0.1415) == []  # narrower than the ball


# ------------------------------------------------------------------------------------------- episodes
@pytest.mark.parametrize("task", ["grab_ball", "empty_goal", "defended_goal"])
def test_scripted_policy_succeeds_on_seeded_episodes(task):
    # Noise off: the policy's logic, independent of the noise model being refitted (the benchmark measures
    # the success rate with noise).
    env = gym.make(ENV_IDS[task], field="challenge_2021", noise=False)
    policy = make_scripted_policy(task, ScriptedParams(field=CHALLENGE_2021))
    successes = 0
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        policy.reset()
        while True:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            if terminated or truncated:
                break
        successes += bool(info["success"])
    assert successes == 3


def test_scripted_policy_is_deterministic():
    env = gym.make(ENV_IDS["empty_goal"], field="challenge_2021")
    runs = []
    for _ in range(2):
        policy = make_scripted_policy("empty_goal", ScriptedParams(field=CHALLENGE_2021))
        obs, _ = env.reset(seed=5)
        actions = []
        for _ in range(60):
            a = policy(obs)
            actions.append(a)
            obs, *_ = env.step(a)
        runs.append(np.array(actions))
    np.testing.assert_array_equal(runs[0], runs[1])


# ------------------------------------------------------------------------------------------- ONNX
def test_onnx_policy_matches_sb3(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from policies.export import export_onnx
    from policies.features import ScaledObservation
    from policies.onnx_policy import OnnxPolicy
    from policies.sb3_policy import SB3Policy

    env = gym.make(ENV_IDS["grab_ball"], field="challenge_2021")
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"features_extractor_class": ScaledObservation, "net_arch": [32, 32]})
    model.learn(256)
    path = export_onnx(model, tmp_path / "grab_ball.onnx", {"task": "grab_ball"})
    onnx_policy = OnnxPolicy(path)
    assert onnx_policy.metadata["task"] == "grab_ball" and onnx_policy.metadata["obs_size"] == OBS_SIZE
    assert onnx_policy.metadata["obs_layout"] == 3 and onnx_policy.obs_layout == 3
    rng = np.random.default_rng(0)
    obs_batch = []
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        obs_batch.append(obs)
        obs, *_ = env.step(rng.uniform(-1, 1, 5).astype(np.float32))
    obs_batch = np.array(obs_batch, dtype=np.float32)
    sb3_actions, _ = model.predict(obs_batch, deterministic=True)
    np.testing.assert_allclose(onnx_policy.act_batch(obs_batch), sb3_actions, atol=1e-5)
    model.save(tmp_path / "grab_ball.zip")
    zp = SB3Policy(tmp_path / "grab_ball.zip")
    np.testing.assert_allclose(zp(obs_batch[3]), onnx_policy(obs_batch[3]), atol=1e-5)


def test_onnx_policy_errors(tmp_path):
    from policies.onnx_policy import OnnxPolicy, PolicyFileError

    with pytest.raises(FileNotFoundError, match="not found"):
        OnnxPolicy(tmp_path / "missing.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(PolicyFileError, match="cannot load"):
        OnnxPolicy(bad)


def test_onnx_policy_rejects_wrong_shapes(tmp_path):
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    from policies.onnx_policy import OnnxPolicy, PolicyFileError

    def model(n_in: int, n_out: int):
        x = helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", n_in])
        y = helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", n_out])
        w = helper.make_tensor("w", TensorProto.FLOAT, [n_in, n_out], np.zeros(n_in * n_out, np.float32).tolist())
        node = helper.make_node("MatMul", ["obs", "w"], ["action"])
        graph = helper.make_graph([node], "g", [x], [y], [w])
        return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])

    wrong_in = tmp_path / "wrong_in.onnx"
    onnx.save(model(10, 5), wrong_in)
    with pytest.raises(PolicyFileError, match="no observation layout"):
        OnnxPolicy(wrong_in)
    ok = tmp_path / "ok.onnx"
    onnx.save(model(OBS_SIZE, 5), ok)
    policy = OnnxPolicy(ok)
    assert np.allclose(policy(np.zeros(OBS_SIZE, np.float32)), 0.0)
    with pytest.raises(ValueError, match="shape"):
        policy(np.zeros(7, np.float32))
    with pytest.raises(ValueError, match="non-finite"):
        policy(np.full(OBS_SIZE, np.nan, np.float32))


# ------------------------------------------------------------------------------------------- training
def test_train_config_validation():
    from policies.train import TrainConfig

    with pytest.raises(ValueError, match="algo"):
        TrainConfig(task="grab_ball", algo="dqn")
    with pytest.raises(ValueError, match="timesteps"):
        TrainConfig(task="grab_ball", timesteps=0)
    with pytest.raises(ValueError, match="unknown task"):
        TrainConfig(task="juggle")


def test_train_policy_end_to_end(tmp_path):
    pytest.importorskip("stable_baselines3")
    from policies.onnx_policy import OnnxPolicy
    from policies.train import TrainConfig, train

    config = TrainConfig(task="grab_ball", timesteps=256, n_envs=2, out=str(tmp_path), field_name="challenge_2021",
                         eval_freq=256, eval_episodes=1, checkpoint_freq=256, bc_episodes=2, bc_epochs=2,
                         dagger_rounds=1, progress_bar=False)
    summary = train(config)
    assert (tmp_path / "grab_ball.zip").is_file() and (tmp_path / "best" / "best_model.zip").is_file()
    assert summary["pretrain"]["samples"] > 0 and "eval_mean_reward" in summary["pretrain"]
    policy = OnnxPolicy(summary["onnx"])
    assert policy.metadata["task"] == "grab_ball" and policy.metadata["bc_episodes"] == 2
    assert policy(np.zeros(OBS_SIZE, np.float32)).shape == (5,)


def test_the_pose_is_the_beliefs_while_known_and_sharp_enough():
    """The estimator takes the observation's belief: the pose while the localiser calls it known and its std
    is at most ``max_pose_sigma``; otherwise only the pose estimate (and the goal by it). No hypothesis: no
    pose, the goal from its slots."""
    truth = Pose2D(1.0, -1.0, 0.5)
    policy = make_scripted_policy("empty_goal", ScriptedParams(field=FIELD))
    est = policy.estimator
    policy(_obs(pose=truth, sigma=0.1))
    assert (est.pose.x, est.pose.y, est.pose.theta) == pytest.approx((1.0, -1.0, 0.5), abs=1e-6)
    assert est.pose_sigma == pytest.approx(0.1, abs=1e-6)
    np.testing.assert_allclose(est.goal_by_pose(), truth.to_local((FIELD.half_length, 0.0)), atol=1e-5)
    policy(_obs(time_left=60 - 1 / 30, pose=truth, sigma=EstimatorParams().max_pose_sigma + 0.1))
    assert est.pose is None and est.pose_estimate is not None
    policy(_obs(time_left=60 - 2 / 30, goal_centre=(2.0, 0.5)))
    assert est.pose is None and est.pose_estimate is None and est.goal_by_pose() is None
    assert policy.snapshot.pose_sigma is None
    fresh = make_scripted_policy("empty_goal", ScriptedParams(field=FIELD))
    fresh(_obs(pose=truth, known=False))  # not known, and nothing to hold it by
    assert fresh.estimator.pose is None and fresh.estimator.pose_estimate is not None


def test_a_belief_not_known_is_held_by_the_last_known_pose_or_by_its_steadiness():
    """Known, then not known but agreeing with the last known pose (carried by the odometry): still the pose.
    A sharp belief never known counts as known after ``hold_steps`` steady steps."""
    p = ScriptedParams(field=FIELD)
    pose = Pose2D(1.0, -1.0, 0.5)
    policy = make_scripted_policy("grab_ball", p)
    policy(_obs(pose=pose))
    policy(_obs(time_left=60 - 1 / 30, pose=Pose2D(1.05, -1.0, 0.5), known=False))
    assert policy.estimator.pose is not None and policy.estimator.held
    policy(_obs(time_left=60 - 2 / 30, pose=Pose2D(2.5, -1.0, 0.5), known=False))  # 1.5 m off: not held
    assert policy.estimator.pose is None
    steady = make_scripted_policy("grab_ball", p)
    known = []
    for i in range(p.estimator.hold_steps + 2):
        steady(_obs(time_left=60 - i / 30, pose=pose, sigma=0.05, known=False))
        known.append(steady.estimator.pose is not None)
    assert not any(known[: p.estimator.hold_steps]) and known[-1]


def test_the_target_goal_seen_tells_a_belief_from_its_mirror_image():
    """Division B looks the same from both halves: a belief at the mirror image of the true pose (turned
    180 degrees about the centre mark) is turned back by the target goal's slots, which it would put at
    the own goal."""
    truth = Pose2D(2.5, 0.5, 0.2)
    mirror = Pose2D(-2.5, -0.5, 0.2 - math.pi)
    policy = make_scripted_policy("empty_goal", ScriptedParams(field=FIELD))
    for known in (True, False):
        policy.reset()
        policy(_obs(pose=mirror, known=known, **_goal_slots(truth)))
        pose = policy.estimator.pose
        assert pose is not None and policy.estimator.flipped
        assert (pose.x, pose.y) == pytest.approx((truth.x, truth.y), abs=1e-5)
        assert math.cos(pose.theta - truth.theta) == pytest.approx(1.0)
    policy.reset()
    policy(_obs(pose=truth, **_goal_slots(truth)))
    assert not policy.estimator.flipped and policy.estimator.pose.x == pytest.approx(truth.x, abs=1e-5)


def test_a_belief_under_which_the_seen_target_goal_cannot_be_is_no_pose():
    """The half field has one goal: a known belief 2 m off sideways puts the goal seen 1.5 m ahead far from
    the target goal, so the policy drops the pose and steers by the goal slots."""
    field = CHALLENGE_2021
    truth = Pose2D(1.5, 0.0, 0.0)
    policy = make_scripted_policy("empty_goal", ScriptedParams(field=field))
    policy(_obs(pose=Pose2D(1.5, 2.0, 0.0), **_goal_slots(truth, field)))
    est = policy.estimator
    assert est.contradicted and est.pose is None and est.pose_estimate is None
    np.testing.assert_allclose(est.raw_goal(decode_slots(_obs(**_goal_slots(truth, field)))), (1.5, 0.0), atol=1e-4)
    policy(_obs(time_left=60 - 1 / 30, pose=truth, **_goal_slots(truth, field)))
    assert not est.contradicted and est.pose is not None


def test_of_two_mirrored_hypotheses_trading_places_the_same_one_is_kept():
    policy = make_scripted_policy("grab_ball", ScriptedParams(field=FIELD))
    a = Pose2D(1.5, 1.0, 0.3)
    b = Pose2D(-1.5, -1.0, 0.3 - math.pi)
    xs = []
    for i, best in enumerate((a, a, b, a, b, b, a)):
        policy(_obs(time_left=60 - i / 30, pose=best, sigma=0.05, known=False))
        xs.append(policy.estimator.pose_estimate.x)
    assert xs == pytest.approx([1.5] * 7, abs=1e-5)


def test_a_belief_that_jumps_against_the_odometry_drops_the_approach_plan():
    """Another hypothesis won (the pose moved 2 m in one step while standing): ``switched``."""
    policy = make_scripted_policy("empty_goal", ScriptedParams(field=FIELD))
    policy(_obs(pose=Pose2D(1.0, 0.0, 0.0)))
    policy(_obs(time_left=60 - 1 / 30, pose=Pose2D(1.05, 0.0, 0.0)))
    assert not policy.estimator.switched
    policy(_obs(time_left=60 - 2 / 30, pose=Pose2D(-1.0, 0.0, math.pi)))
    assert policy.estimator.switched


def test_a_ball_near_the_own_defense_area_is_taken_from_the_goal_side_after_sharpening_the_pose():
    """Scoring, a ball 0.2 m in front of the own defense area, 3 m from the target goal, the robot beside it:
    first back to ``localise`` until the pose's std is below ``precise_sigma``, then round to the ball's goal side rather than straight at
    it (which would put the footprint between the ball and the area)."""
    field = LAB_4X3
    policy = make_scripted_policy("empty_goal", ScriptedParams(field=field))
    p = policy.params
    pose = Pose2D(-1.0, 0.5, -math.pi / 2)  # facing the ball at (-1.0, 0.0), 0.5 m ahead
    ball = tuple(pose.to_local((-1.0, 0.0)))
    t = 60.0
    reasons = set()
    action = None
    for k in range(60):
        t -= 1 / 30
        sigma = 0.32 if k < 30 else 0.1  # the localiser sharpens its pose while the robot watches
        action = policy(_obs(time_left=t, ball=ball, pose=pose, sigma=sigma, **_goal_slots(pose, field)))
        if policy.info["last_transition"]:
            reasons.add(policy.info["last_transition"][2])
    assert any("defense area" in r for r in reasons)
    assert policy.state is State.APPROACH and policy.pose_sigma <= p.localise.precise_sigma
    # The goal-side standoff point is ahead-left (towards the target goal); the direct approach is straight on.
    assert action[0] > 0 and action[1] > 0.5 * action[0]


def test_unlocalised_carry_beside_the_own_defense_area_follows_its_side():
    """Holding the ball beside the own defense area with only an uncertain pose estimate: the dribble goes
    along the area's side (+x), not straight at the goal across the area's corner."""
    field = LAB_4X3
    est = Pose2D(-1.5, 1.15, -0.3)
    carry = Carry(ScriptedParams(field=field), False, SimpleNamespace(pose_estimate=est), motion=None, go=None)
    goal = est.to_local((field.half_length, 0.0))
    cmd = carry.carry_towards(goal, Proprioception())
    v = np.array([math.cos(est.theta) * cmd.vx - math.sin(est.theta) * cmd.vy,
                  math.sin(est.theta) * cmd.vx + math.cos(est.theta) * cmd.vy])  # attack frame
    assert v[0] > 0.1 and abs(v[1]) < 0.05 * v[0]


def test_shield_keeps_a_correction_from_driving_into_a_defense_area():
    policy, own = _facing_the_defense_area()
    faster = own.copy()
    faster[0] = 1.0  # full speed at the area
    shielded = policy.shield(faster, own)
    assert shielded[0] <= own[0] + 1e-5  # no faster towards it than the script's own limit
    backwards = own.copy()
    backwards[0] = -0.5
    np.testing.assert_allclose(policy.shield(backwards, own), backwards, atol=1e-6)  # away: untouched
    sideways = own.copy()
    sideways[2] = 0.7  # a turn moves no footprint
    np.testing.assert_allclose(policy.shield(sideways, own), sideways, atol=1e-6)


def test_shield_never_cuts_the_scripts_own_motion():
    policy, own = _facing_the_defense_area()
    own_fast = own.copy()
    own_fast[0] = 0.8  # faster than the barrier allows, as the script's own secure push may be
    np.testing.assert_allclose(policy.shield(own_fast, own_fast), own_fast, atol=1e-6)
    more = own_fast.copy()
    more[0] = 1.0
    assert policy.shield(more, own_fast)[0] == pytest.approx(0.8, abs=1e-5)


def test_shield_uses_the_pose_estimate_without_a_pose():
    f = FIELD
    estimate = SimpleNamespace(pose=None, pose_estimate=None, pose_sigma=float("inf"))
    shield = Shield(ScriptedParams(field=FIELD), True, estimate)
    toward = np.array([1.0, 0.0, 0.0, -1.0, -1.0], np.float32)
    idle = np.array([0.0, 0.0, 0.0, -1.0, -1.0], np.float32)
    np.testing.assert_array_equal(shield.shield_action(toward, idle), toward)  # nothing known: nothing to limit
    estimate.pose_estimate = Pose2D(f.half_length - f.defense_depth - 0.2, 0.0, 0.0)  # rough: no pose
    assert shield.shield_action(toward, idle)[0] < 0.5


def _secure_push(x: float) -> float:
    """Forward speed (m/s) of an empty_goal policy localised at attack-frame (x, 0) facing the target goal,
    in capture with the break-beam just fired."""
    pose = Pose2D(x, 0.0, 0.0)
    policy = make_scripted_policy("empty_goal", ScriptedParams(field=FIELD))
    slots = {**_goal_slots(pose), "ball": (policy.params.ball_offset, 0.0)}
    _run(policy, [_obs(pose=pose, **slots)] * 10)
    assert policy.info["pose"] is not None
    policy._go(State.CAPTURE, "test")
    action = policy(_obs(sensor=True, pose=pose, **slots))
    assert policy.state is State.CAPTURE
    return float(action[0]) * policy.params.limits.max_speed


def test_the_secure_push_slows_before_a_defense_area_but_never_stops():
    # 0.15 m in front of the target defense area the push drops to secure_min_speed (at capture_speed the
    # robot's momentum carried it into the area); in the open field it stays at capture_speed.
    p = ScriptedParams(field=FIELD)
    assert _secure_push(FIELD.half_length - FIELD.defense_depth - 0.15) == pytest.approx(p.shield.secure_min_speed, abs=1e-3)
    assert _secure_push(FIELD.half_length - FIELD.defense_depth - 1.5) == pytest.approx(p.approach.capture_speed, abs=1e-3)
    with pytest.raises(ValueError, match="secure_min_speed"):
        ScriptedParams(field=FIELD, shield=ShieldParams(secure_min_speed=p.approach.capture_speed + 0.1))
