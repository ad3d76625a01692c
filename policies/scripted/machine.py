"""Scripted state-machine policies for the three Vision Blackout tasks.

They read only the observation vector (``perception.observation``), never the simulator, so the same
object drives the simulated robot and the real one: ``action = policy(observation)``, ``policy.reset()``
between trials, ``policy.snapshot`` (a typed, frozen view of its state: what ``policies.residual`` reads)
and ``policy.info`` (the same as a dict, for debugging).

Frames and units: observation positions are in the robot frame (x forward, y left, m); angles in rad,
counter-clockwise; the clock is the observation's ``time_left`` (s). Two more frames are kept internally:

* the *start frame*: the robot's pose at reset, integrated from the odometry velocities (dead reckoning);
* the *attack frame*: origin at the field centre, x towards the target goal (the field frame when the
  target is the positive goal). The robot's pose in it is the self-localiser's belief, read from the
  observation's pose group (``perception.observation.decode_pose``; used while the localiser calls it
  known and its std is below ``max_pose_sigma``); then it knows where the walls and both defense areas
  are. Without it the policy falls back on what it sees (the goal slots) and a blind exploration.

The package splits the policy by job (the observation is read with ``perception.observation.decode``): ``geometry`` (poses,
defense areas, open gaps, detours), ``estimator`` (clock, odometry, the policy's own ball, the pose from the
belief), ``shield`` (velocity barriers), the behaviours
``search`` (search / explore), ``approach`` (localise / approach / capture) and ``carry`` (carry / kick) on
the primitives of ``motion``, and this module, the state machine that switches between them; ``params``
holds their tuning, one dataclass per part.

States (``State``)
------------------
search      turn in place at ``search_omega`` for a full turn, looking for the ball (holding the ball: the
            goal, at ``hold_omega`` so that the dribbler keeps it); localised, the turn ends as soon as the
            places round the robot have all been looked at;
explore     localised: sweep the field, driving towards the nearest cell of a coverage grid the camera has
            not yet looked at (``search.Coverage``; waypoints inside the walls and clear of the defense
            areas, which the drive goes round). Not localised: a star of out-and-back legs of growing
            length around the start point (the field's position is unknown, so every leg is a risk; going
            back to the start point is not), a search turn at each leg's end; a waypoint blocked by a wall
            is given up;
localise    (scoring tasks; the self-pose, not ``perception.localization``'s box-to-floor projection) about
            to approach the ball without a known pose, or with one too rough for a ball near a defense
            area: turn to the goal (by the pose estimate, else as last seen; driving towards it while it is
            farther than ``localise_distance``) and watch it until the localiser's pose is good enough (at
            most ``look_budget`` / ``precise_look_budget`` s per trial), since the defense areas are
            invisible until then;
approach    drive to the ball facing it, slowing down as it gets near; a ball far from the target goal (near
            the own defense area) from the goal side, or from the field's side beside that area; otherwise,
            localised, from a direction that keeps the robot out of the defense areas and inside the field;
capture     dribbler on, creep onto the ball with the flat front centred on it until the break-beam fires,
            then on for ``secure_time`` (slower before a defense area: ``secure_min_speed``);
hold        (GrabBall) stop with the ball on the dribbler;
carry       holding the ball, goal known: a ball taken at a wall (or behind a goal line) is first dragged
            out, the robot backing off straight with it (``drag_clear``); localised, move the ball to the kick spot (at most
            ``kick_distance`` from the goal, outside the defense area) while turning about the ball to face
            the aim point: the goal centre, or in ScoreDefendedGoal the middle of the wider gap between the
            defender and a post; not localised, dribble towards the seen goal and, still without a pose
            ``raw_stop_distance`` from it, kick once aimed at it;
kick        flat kick at ``kick_fraction`` of the maximum kick speed once aligned and settled;
follow      after the kick: stop and wait; if the trial goes on, look for the ball again.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from perception.action import RobotCommand, command_to_action
from perception.observation import Proprioception, SlotView, decode
from policies.scripted.approach import Approach
from policies.scripted.carry import Aim, Carry
from policies.scripted.estimator import NO_BALL, Estimator
from policies.scripted.geometry import Pose2D, defense_rects, point_rect_distance
from policies.scripted.motion import Motion
from policies.scripted.params import ScriptedParams
from policies.scripted.search import Search
from policies.scripted.shield import Shield
from policies.scripted.states import BALL_TASKS, State, canonical_task


@dataclass(frozen=True)
class Snapshot:
    """The state machine after its last step (``ScriptedPolicy.snapshot``)."""

    state: State
    state_since: float
    """When the state was entered (s since reset)."""
    last_transition: tuple[str, str, str, float] | None
    """(from, to, reason, time) of the last transition, None before the first."""
    time: float
    """s since reset."""
    pose: Pose2D | None
    """The localised pose (attack frame), None when not localised."""
    pose_sigma: float | None
    """The belief's position std (m; None without a hypothesis; one too rough is no ``pose``)."""
    look_time: float
    """Time spent in ``localise`` in this trial (s)."""
    pose_trusted: bool
    """Whether the pose is trusted from outside (``ScriptedPolicy.trust_pose``)."""
    aim: Aim | None
    """The current aim (``carry`` only)."""
    kicks: int


class ScriptedPolicy:
    """State machine for one task; callable: ``action = policy(observation)``.

    ``task`` is ``grab_ball``, ``empty_goal`` or ``defended_goal`` (or an alias / env id). The action is a
    float32 array (5,) in the layout of ``perception.action``.
    """

    def __init__(self, task: str, params: ScriptedParams) -> None:
        self.task = canonical_task(task)
        if self.task not in BALL_TASKS:
            raise ValueError(f"ScriptedPolicy plays {', '.join(BALL_TASKS)}, not {self.task}: use "
                             "make_scripted_policy (move_to_point: policies.scripted.move_to_point)")
        if not isinstance(params, ScriptedParams):
            raise ValueError(f"params must be a ScriptedParams, got {type(params).__name__}")
        self.params = params
        scoring = self.task != "grab_ball"
        defended = self.task == "defended_goal"
        self._scoring = scoring
        self._est = Estimator(params.estimator, params.field, params.robot)
        self._shield = Shield(params, scoring, self._est)
        self._motion = Motion(params, scoring, self._est, self._shield)
        self._search = Search(params, scoring, self._est, self._motion, self._go)
        self._approach = Approach(params, scoring, self._est, self._shield, self._motion, self._go)
        self._carry = Carry(params, defended, self._est, self._motion, self._go)
        self.reset()

    # ------------------------------------------------------------------ interface
    def reset(self) -> None:
        self._est.reset()
        self._shield.reset_margins()
        self._search.reset()
        self._approach.reset()
        self._carry.reset()
        self._state = State.SEARCH
        self._state_since = 0.0
        self._last_transition: tuple[str, str, str, float] | None = None
        self._turned = 0.0
        self._look_time = 0.0
        self._pose_trusted = False
        self._search_with_ball = False
        self._sensor_since: float | None = None

    @property
    def state(self) -> State:
        return self._state

    @property
    def estimator(self) -> Estimator:
        """The policy's own estimates (odometry, ball, pose)."""
        return self._est

    @property
    def pose_sigma(self) -> float:
        """Std (m) of the localised position; inf if none."""
        return self._est.pose_sigma

    @property
    def snapshot(self) -> Snapshot:
        est = self._est
        return Snapshot(
            state=self._state,
            state_since=self._state_since,
            last_transition=self._last_transition,
            time=self._est.time,
            pose=self._est.pose,
            pose_sigma=None if est.pose_estimate is None else float(est.pose_sigma),
            look_time=self._look_time,
            pose_trusted=self._pose_trusted,
            aim=self._carry.aim,
            kicks=self._carry.kicks,
        )

    @property
    def info(self) -> dict[str, Any]:
        """``snapshot`` as a dict for debugging: state (its name), state_since, last_transition, time, pose
        ((x, y, theta) or None), aim (a dict or None), kicks, pose_sigma, look_time, pose_trusted."""
        s = self.snapshot
        return {
            "state": s.state.value,
            "state_since": s.state_since,
            "last_transition": s.last_transition,
            "time": s.time,
            "pose": None if s.pose is None else (s.pose.x, s.pose.y, s.pose.theta),
            "aim": None if s.aim is None else asdict(s.aim),
            "kicks": s.kicks,
            "pose_sigma": s.pose_sigma,
            "look_time": s.look_time,
            "pose_trusted": s.pose_trusted,
        }

    def trust_pose(self) -> bool:
        """Approach the ball with the pose the policy has, however rough, without (more) ``localise``: a
        decision taken from outside (``policies.residual``'s learned gate). Taken in approach or localise
        only and with a pose (returns whether it was): without one the robot would drive blind past the
        defense areas and lines. It holds until the state leaves approach / localise / capture, and counts
        for nothing while the ball lies within ``untrusted_own_area_distance`` of the own defense area."""
        if self._state not in (State.APPROACH, State.LOCALISE) or self._est.pose is None:
            return False
        self._pose_trusted = True
        return True

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        return self.act(observation)

    def act(self, observation: np.ndarray) -> np.ndarray:
        slots, proprio, belief = decode(observation)  # raises ValueError for a wrong shape or non-finite values
        est = self._est
        est.update(slots, proprio, belief, take_remembered_ball=self._state in (State.SEARCH, State.EXPLORE))
        if est.switched:
            self._approach.forget_plan()
        self._turned += abs(est.motion.omega) * est.dt
        self._search.observe()
        cmd = self._step(slots, proprio)
        if self._state is State.CAPTURE and proprio.ball_sensor:
            cmd = self._shield.limit_secure_push(cmd)
        else:
            cmd = self._shield.safe(cmd, self._state in (State.APPROACH, State.CAPTURE, State.EXPLORE), est.dt)
        return command_to_action(cmd, self.params.limits)

    def shield(self, action: np.ndarray, own_action: np.ndarray) -> np.ndarray:
        """``action`` (e.g. ``own_action``, this policy's action, plus a learned correction) limited so
        that it drives the robot no faster towards a defense area (scoring tasks) than this policy's own
        limits allow or than ``own_action`` does, whichever is more (``Shield.shield_action``).
        Call it after ``act`` on the same observation; it changes no state."""
        return self._shield.shield_action(action, own_action)

    # ------------------------------------------------------------------ bookkeeping
    def _go(self, state: State, reason: str) -> None:
        if state is self._state:
            return
        t = self._est.time
        self._last_transition = (self._state.value, state.value, reason, round(t, 3))
        self._state = state
        self._state_since = t
        if state not in (State.APPROACH, State.CAPTURE, State.LOCALISE):
            self._pose_trusted = False
        if state not in (State.APPROACH, State.CAPTURE):
            self._shield.reset_margins()
            self._approach.forget_progress()
        self._turned = 0.0
        if state is not State.CAPTURE:
            self._approach.forget_plan()
        if state is not State.CARRY:
            self._carry.forget_aim()

    def _goal_known(self, slots: dict[str, SlotView]) -> bool:
        return self._est.pose is not None or self._est.raw_goal(slots) is not None

    def _ball_near_defense_area(self, slots: dict[str, SlotView], distance: float | None = None,
                                own_only: bool = False) -> bool:
        """Scoring tasks: whether the known ball is within ``distance`` (default ``precise_ball_distance``)
        of a defense area (``own_only``: of the own one), by the pose estimate (used however uncertain;
        False without one)."""
        est = self._est.pose_estimate
        ball = slots["ball"]
        if est is None or not ball.known or not self._scoring:
            return False
        b = est.to_parent((ball.x, ball.y))
        distance = self.params.localise.precise_ball_distance if distance is None else distance
        rects = defense_rects(self.params.field, 0.0)
        return any(point_rect_distance(b, r) < distance for r in (rects[1:] if own_only else rects))

    def _scanning(self) -> bool:
        """Scoring tasks: the first search turn continues after the ball is seen until the goal is known or
        the turn is complete, so that the robot knows where the defense areas are before it moves."""
        return (self._scoring and self._state is State.SEARCH and self._last_transition is None
                and self._est.pose is None and self._turned <= self.params.search.search_turn)

    def _with_ball_search(self) -> bool:
        return self._search_with_ball and self._state in (State.SEARCH, State.EXPLORE)

    # ------------------------------------------------------------------ the machine
    def _step(self, slots: dict[str, SlotView], proprio: Proprioception) -> RobotCommand:
        p = self.params
        est = self._est
        holding = proprio.ball_sensor
        s = self._state
        if s is State.KICK:
            self._go(State.FOLLOW, "kicked")
            return RobotCommand()
        if s is State.FOLLOW:
            if est.time - self._state_since < p.carry.follow_time:
                return RobotCommand()
            self._go(State.SEARCH, "no goal after the kick")
        s = self._state
        scoring = self._scoring
        if not holding:
            self._sensor_since = None
        elif self._sensor_since is None:
            self._sensor_since = est.time
        secured = holding and est.time - self._sensor_since >= p.approach.secure_time
        if s is State.HOLD and est.time - self._state_since > p.approach.hold_retry_time:
            self._go(State.CAPTURE, "not yet holding the ball")  # the break-beam fires before contact
            self._sensor_since = est.time
            secured = False
        s = self._state
        if holding and s in (State.APPROACH, State.SEARCH, State.EXPLORE) and not self._with_ball_search():
            self._go(State.CAPTURE, "ball at the dribbler")
        s = self._state
        if secured and s is State.CAPTURE:
            if not scoring:
                self._go(State.HOLD, "ball on the dribbler")
            elif self._goal_known(slots):
                self._go(State.CARRY, "ball on the dribbler, goal known")
            else:
                self._go(State.SEARCH, "ball on the dribbler, looking for the goal")
                self._search_with_ball = True
        elif not holding and (s in (State.HOLD, State.CARRY) or self._with_ball_search()):
            self._search_with_ball = False
            if not slots["ball"].visible:  # the remembered ball was the one on the dribbler: gone
                est.drop_ball()
                slots["ball"] = NO_BALL
            self._go(State.APPROACH if slots["ball"].known else State.SEARCH, "ball lost from the dribbler")

        s = self._state
        with_ball = self._with_ball_search()
        if s in (State.SEARCH, State.EXPLORE):
            if with_ball and self._goal_known(slots):
                self._search_with_ball = False
                self._go(State.CARRY, "goal found")
            elif not with_ball and slots["ball"].known and not self._scanning():
                self._go(State.APPROACH, "ball known")
        elif s in (State.APPROACH, State.CAPTURE, State.LOCALISE) and not slots["ball"].known:
            self._go(State.SEARCH, "ball lost from sight")

        s = self._state
        lp = p.localise
        trusted = self._pose_trusted and not self._ball_near_defense_area(slots, lp.untrusted_own_area_distance,
                                                                          own_only=True)
        if s is State.APPROACH and scoring and est.raw_goal(slots) is not None and not trusted:
            if est.pose is None and self._look_time < lp.look_budget:
                self._go(State.LOCALISE, "no pose: watch the goal before approaching")
            elif self._look_time < lp.precise_look_budget and est.pose_sigma > lp.precise_enter_sigma \
                    and self._ball_near_defense_area(slots):
                self._go(State.LOCALISE, "ball near a defense area: sharpen the pose before approaching")
        elif s is State.LOCALISE and trusted:
            self._go(State.APPROACH, "pose trusted (from outside)")
        elif s is State.LOCALISE:
            precise = self._ball_near_defense_area(slots)
            budget = lp.precise_look_budget if precise else lp.look_budget
            if est.pose is not None and (not precise or est.pose_sigma <= lp.precise_sigma):
                self._go(State.APPROACH, "localised")
            elif self._look_time >= budget or est.raw_goal(slots) is None:
                self._go(State.APPROACH, "look budget spent, approaching without a" + (" sharp" if est.pose else "") + " pose")
        s = self._state
        if s is State.LOCALISE:
            self._look_time += est.dt
            return self._approach.localise(slots)
        if s is State.SEARCH:
            return self._search.search(slots, with_ball, self._turned)
        if s is State.EXPLORE:
            return self._search.explore(slots, with_ball)
        if s is State.CAPTURE and holding:
            return RobotCommand(vx=p.approach.capture_speed, dribbler=True)  # straight on until the ball is secured
        if s in (State.APPROACH, State.CAPTURE):
            return self._approach.approach(slots, s)
        if s is State.HOLD:
            return RobotCommand(dribbler=True)
        cmd = self._carry.carry(slots, proprio)
        if cmd is None:  # neither localised nor the goal seen
            self._search_with_ball = True
            self._go(State.SEARCH, "goal lost")
            return self._motion.orbit(0.0)
        return cmd


def make_scripted_policy(task_name: str, params: ScriptedParams):
    """The scripted policy for ``task_name`` (``grab_ball``, ``empty_goal``, ``defended_goal``, ``move_to_point``
    or an env id): a ``ScriptedPolicy``, or for move_to_point a ``MoveToPointPolicy``; ``params`` carries the
    field played on."""
    if canonical_task(task_name) == "move_to_point":
        from policies.scripted.move_to_point import MoveToPointPolicy

        return MoveToPointPolicy(params)
    return ScriptedPolicy(task_name, params)
