"""A `gfvla.plan/1` plan as a py_trees behaviour tree that drives the block world's two arms.

    plan (Sequence)
      step 0 PickObjDual            one side:  Retry(2) > Sequence[pick skill, verify held]
      step 1 PlaceObjDual           two sides: Parallel(all) > [Retry > Sequence[...] per arm]
      ...

One tick of the tree is one 5 Hz control step: every running skill sets its arm's next command, then the caller
steps the env once with both arms' commands, so the two sides of a dual step move at the same time. Each `verify`
becomes a condition checked on the world state (Pick: the block is in that arm's fingers, lifted >= 2 cm off where
it lay; Place: the block rests at its goal within the task's tolerances, released). A failed check re-runs the
side once (a retried placement grasps the block again where it lies); a second failure fails the tree, and
`NodeOutcome` says which step, arm, object and why.

Arm choice: `plan` keeps the plan's sides; `cross-hand` applies the paper's rule (`gfvla_data.crosshand`) to single
steps at the moment the pick starts (arms' positions, block, goal). Either way the human-concordance reward of the
rule against the plan's (the demonstrator's) hand is recorded per single pick. Dual steps keep their sides: the
rule could give one arm both blocks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import py_trees
from py_trees.common import Status

from gfvla_data.crosshand import CrossHandDecision, score_choice
from gfvla_data.errors import GfvlaError
from gfvla_data.plan import Plan
from lerobot_env_gfvla.blocks import SHAPES
from lerobot_env_gfvla.geometry import yaw_error
from lerobot_env_gfvla.placement import PLACEMENT_MODES, Placement, placement_from_param
from lerobot_env_gfvla.scene import ARMS
from lerobot_env_gfvla.sim import BlockWorld
from lerobot_env_gfvla.skill_backends import ScriptedSkills, SkillBackend, SkillFailed
from lerobot_env_gfvla.skills import ArmCommands, Goal
from lerobot_env_gfvla.success import MAX_TILT, check_slot, tilt_of
from lerobot_env_gfvla.tasks import TaskSpec

ARM_CHOICES = ("cross-hand", "plan")
LIFT_M = 0.02  # a grasp counts once the block is this far above where it lay (as the env's grasp events)


@dataclass
class NodeOutcome:
    """What one side of one plan node did."""

    step: int
    node: str  # PickObjDual | PlaceObjDual
    side: str  # the plan's side
    object: str
    arm: str | None = None  # the arm that executed it
    status: str = "not_run"  # not_run | running | success | failure
    attempts: int = 0
    reason: str = ""

    def to_dict(self) -> dict:
        return {
            "step": self.step,
            "node": self.node,
            "side": self.side,
            "object": self.object,
            "arm": self.arm,
            "status": self.status,
            "attempts": self.attempts,
            "reason": self.reason,
        }


@dataclass
class Execution:
    """Shared state of one run: the world, the arms' commands, and what was decided and observed."""

    world: BlockWorld
    task: TaskSpec
    cmds: ArmCommands
    dt: float
    placement_mode: str = "plan"
    arm_choice: str = "cross-hand"
    arm_of: dict[str, str] = field(default_factory=dict)  # object -> arm that picked it
    placed: list[str] = field(default_factory=list)
    placements: dict[str, Placement] = field(default_factory=dict)
    outcomes: list[NodeOutcome] = field(default_factory=list)
    decisions: list[CrossHandDecision] = field(default_factory=list)
    moving: dict[str, bool] = field(default_factory=dict)  # arm -> its command changed in this tick
    # (verify said placed, the task's own slot check agrees) per checked placement with a slot: for VC
    verifications: list[tuple[bool, bool]] = field(default_factory=list)
    skills: SkillBackend = field(default_factory=ScriptedSkills)  # where each node's motion comes from

    def goal(self, block: str) -> Goal | None:
        p = self.placements.get(block)
        return None if p is None else p.goal(self.world, self.placement_mode, p.reference in self.placements)


def held_check(ex: Execution, o: NodeOutcome, rest_z: float) -> tuple[bool, str]:
    """Pick's verify condition on the world now: (holds, why / why not)."""
    w = ex.world
    pose = w.block_pose(o.object)
    holder = w.held_by(o.object)
    if holder != o.arm:
        return False, (
            f"{o.object} is not in the {o.arm} gripper after the grasp "
            f"({'held by the ' + holder + ' gripper' if holder else 'not held'}; it lies at "
            f"x {pose.pos[0]:.3f}, y {pose.pos[1]:.3f}, z {pose.pos[2]:.3f} m)"
        )
    lift = float(pose.pos[2]) - rest_z
    if lift < LIFT_M:
        return (
            False,
            f"{o.object} rose only {lift * 100:.1f} cm in the {o.arm} gripper (needs {LIFT_M * 100:.0f} cm)",
        )
    return True, f"{o.object} held by the {o.arm} gripper, lifted {lift * 100:.1f} cm"


def placed_check(ex: Execution, o: NodeOutcome) -> tuple[bool, str]:
    """Place's verify condition on the world now: (holds, why / why not)."""
    w = ex.world
    goal = ex.goal(o.object)
    pose = w.block_pose(o.object)
    shape = w.block_shape[o.object]
    where = ex.placements[o.object].describe(ex.placement_mode)
    err = float(np.linalg.norm(pose.pos - goal.pos))
    reasons = []
    holder = w.held_by(o.object)
    if holder:
        reasons.append(f"still held by the {holder} gripper")
    else:
        # fingers resting on a block that stands on the table: not held, but the task check counts it as not
        # released; a policy-driven place must let go before the node succeeds
        touching = [a for a in ARMS if f"{a}_gripper" in w.contacts(o.object)]
        if touching:
            reasons.append(f"still touched by the {touching[0]} gripper")
    if err > ex.task.pos_tol:
        reasons.append(f"{err * 100:.1f} cm from its goal (tolerance {ex.task.pos_tol * 100:.1f} cm)")
    if ex.task.yaw_tol < np.pi:
        yerr = yaw_error(float(pose.rpy[2]), goal.yaw, SHAPES[shape].symmetry)
        if yerr > ex.task.yaw_tol:
            reasons.append(
                f"yaw {np.degrees(yerr):.1f} deg off (tolerance {np.degrees(ex.task.yaw_tol):.0f} deg)"
            )
    tilt = tilt_of(pose.quat)
    if tilt > MAX_TILT:
        reasons.append(f"tilted {np.degrees(tilt):.0f} deg")
    if reasons:
        return False, f"{where}: " + ", ".join(reasons)
    return True, f"{where}: {err * 1000:.1f} mm from its goal"


class SkillNode(py_trees.behaviour.Behaviour):
    """Runs one plan side's skill from the execution's skill back-end: one command per tick until the skill
    ends (success, then the verify node checks) or the back-end gives up (failure, with its reason)."""

    def __init__(self, name: str, ex: Execution, outcome: NodeOutcome, fixed_arm: str | None):
        super().__init__(name)
        self.ex, self.outcome, self.fixed_arm = ex, outcome, fixed_arm
        self._skill = None
        self.rest_z = float("nan")

    def _choose_arm(self) -> str:
        ex, o = self.ex, self.outcome
        if o.node == "PlaceObjDual":
            return ex.arm_of.get(o.object, self.fixed_arm or o.side)
        w = ex.world
        goal = ex.goal(o.object)
        if self.fixed_arm is None and goal is not None and o.attempts == 0:
            d = score_choice(
                w.tcp_pose("left").pos,
                w.tcp_pose("right").pos,
                w.block_pose(o.object).pos,
                goal.pos,
                used=o.side,
            )
            ex.decisions.append(d)
            if ex.arm_choice == "cross-hand":
                return d.chosen
        return ex.arm_of.get(o.object, self.fixed_arm or o.side)

    def initialise(self) -> None:
        ex, o = self.ex, self.outcome
        arm = self._choose_arm()
        o.arm = arm
        o.status = "running"
        o.attempts += 1
        ex.arm_of[o.object] = arm
        self.rest_z = float(ex.world.block_pose(o.object).pos[2])
        self._skill = ex.skills.skill(ex, o, self.condition)

    def condition(self) -> tuple[bool, str]:
        """This side's verify condition on the world now."""
        if self.outcome.node == "PickObjDual":
            return held_check(self.ex, self.outcome, self.rest_z)
        return placed_check(self.ex, self.outcome)

    def update(self) -> Status:
        before = {a: self.ex.cmds.cmd[a].copy() for a in ARMS}
        try:
            next(self._skill)
        except StopIteration:
            return Status.SUCCESS
        except SkillFailed as exc:
            self.outcome.status, self.outcome.reason = "failure", str(exc)
            self.feedback_message = str(exc)
            return Status.FAILURE
        for a in ARMS:
            if np.any(self.ex.cmds.cmd[a] != before[a]):
                self.ex.moving[a] = True
        return Status.RUNNING


class VerifyHeld(py_trees.behaviour.Behaviour):
    """Pick's verify: the block is in the arm's fingers and lifted off where it lay."""

    def __init__(self, name: str, ex: Execution, outcome: NodeOutcome, skill: SkillNode):
        super().__init__(name)
        self.ex, self.outcome, self.skill = ex, outcome, skill

    def update(self) -> Status:
        ok, why = held_check(self.ex, self.outcome, self.skill.rest_z)
        if not ok:
            return self._fail(why)
        self.outcome.status, self.outcome.reason = "success", why
        return Status.SUCCESS

    def _fail(self, reason: str) -> Status:
        self.outcome.status, self.outcome.reason = "failure", reason
        self.feedback_message = reason
        return Status.FAILURE


class VerifyPlaced(py_trees.behaviour.Behaviour):
    """Place's verify: the block rests at its goal (absolute or relative to its reference) within the task's
    position and yaw tolerances, upright, and no gripper holds it."""

    def __init__(self, name: str, ex: Execution, outcome: NodeOutcome):
        super().__init__(name)
        self.ex, self.outcome = ex, outcome

    def update(self) -> Status:
        ex, w, o = self.ex, self.ex.world, self.outcome
        ok, why = placed_check(ex, o)
        slot = next((s for s in w.layout.slots if s.block == o.object), None)
        if slot is not None:
            ex.verifications.append((ok, bool(check_slot(w, w.layout, slot).ok)))
        if not ok:
            o.status, o.reason = "failure", why
            self.feedback_message = why
            return Status.FAILURE
        if o.object not in ex.placed:
            ex.placed.append(o.object)
        o.status, o.reason = "success", why
        return Status.SUCCESS


class Unverified(py_trees.behaviour.Behaviour):
    """Without CoT verification (ablation): the side counts as done when its skill ends."""

    def __init__(self, name: str, ex: Execution, outcome: NodeOutcome):
        super().__init__(name)
        self.ex, self.outcome = ex, outcome

    def update(self) -> Status:
        o = self.outcome
        o.status, o.reason = "success", "not verified"
        if o.node == "PlaceObjDual" and o.object not in self.ex.placed:
            self.ex.placed.append(o.object)
        return Status.SUCCESS


def _side_subtree(ex: Execution, outcome: NodeOutcome, verify: bool, fixed_arm: str | None):
    label = f"{outcome.step}:{outcome.node}:{outcome.side}:{outcome.object}"
    skill = SkillNode(f"{label}:skill", ex, outcome, fixed_arm)
    if not verify:
        return py_trees.composites.Sequence(
            label, memory=True, children=[skill, Unverified(f"{label}:done", ex, outcome)]
        )
    check = (
        VerifyHeld(f"{label}:verify", ex, outcome, skill)
        if outcome.node == "PickObjDual"
        else VerifyPlaced(f"{label}:verify", ex, outcome)
    )
    seq = py_trees.composites.Sequence(label, memory=True, children=[skill, check])
    return py_trees.decorators.Retry(f"{label}:retry_once", seq, num_failures=2)


def build_tree(plan: Plan, ex: Execution, verify: bool = True) -> py_trees.behaviour.Behaviour:
    """The behaviour tree of `plan` over the world in `ex`; a plan naming a block that is not in the scene,
    placing a block it never picked, or holding one object twice in a dual step is refused in one line."""
    if ex.placement_mode not in PLACEMENT_MODES:
        raise GfvlaError(f"placement mode {ex.placement_mode!r}: use one of {list(PLACEMENT_MODES)}")
    if ex.arm_choice not in ARM_CHOICES:
        raise GfvlaError(f"arm choice {ex.arm_choice!r}: use one of {list(ARM_CHOICES)}")
    blocks = set(ex.world.block_ids)
    steps = []
    picked: set[str] = set()
    for i, step in enumerate(plan.steps):
        where = f"plan step {i} ({step.node})"
        if step.node not in ("PickObjDual", "PlaceObjDual"):
            raise GfvlaError(f"{where}: unknown node; a plan has PickObjDual and PlaceObjDual nodes only")
        sides = [(s, step.param[s]) for s in ARMS if step.param.get(s) is not None]
        if not sides:
            raise GfvlaError(f"{where}: both sides are null; a node must name an object for at least one arm")
        objects = []
        for side, value in sides:
            if step.node == "PlaceObjDual":
                p = placement_from_param(value, f"{where}, {side}")
                if ex.placement_mode == "absolute" and p.pose is None:
                    raise GfvlaError(
                        f"{where}, {side}: {p.object} has no absolute pose; use placement mode 'plan'"
                    )
                if p.reference is not None and p.reference not in blocks:
                    raise GfvlaError(
                        f"{where}, {side}: relative to {p.reference!r}, which is not in this scene "
                        f"(blocks: {sorted(blocks)})"
                    )
                ex.placements[p.object] = p
                obj = p.object
                if obj not in picked:
                    raise GfvlaError(f"{where}, {side}: places {obj!r}, which no earlier PickObjDual picks")
            else:
                obj = str(value)
                picked.add(obj)
            if obj not in blocks:
                raise GfvlaError(
                    f"{where}, {side}: {obj!r} is not in this scene (blocks: {sorted(blocks)}); "
                    "check the plan's object names against the task"
                )
            objects.append(obj)
        if len(set(objects)) < len(objects):
            raise GfvlaError(
                f"{where}: both arms hold {objects[0]!r}; a dual step moves two different objects"
            )
        dual = len(sides) == 2
        children = []
        for (side, _), obj in zip(sides, objects):
            outcome = NodeOutcome(i, step.node, side, obj)
            ex.outcomes.append(outcome)
            children.append(_side_subtree(ex, outcome, verify, fixed_arm=side if dual else None))
        if dual:
            steps.append(
                py_trees.composites.Parallel(
                    f"{i}:{step.node}:dual",
                    policy=py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=True),
                    children=children,
                )
            )
        else:
            steps.append(children[0])
    return py_trees.composites.Sequence("plan", memory=True, children=steps)
