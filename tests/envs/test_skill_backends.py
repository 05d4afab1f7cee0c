"""The skill back-end switch of plan execution: a policy drives the tree's nodes (`--skills policy`).

Success through this path is shown by a stand-in policy that replays the scripted pick and place through
`select_action`; a real (untrained, tiny) GF-VLA checkpoint loaded as eval-policy loads it fails at the node's step
budget with the node and reason; the user's errors are one line."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from conftest import one_line_error

from gfvla_data.errors import GfvlaError
from gfvla_data.plan import Plan

TASK, SEED = "single_hand_move", 2
GOAL = [0.08, 0.1, 0.025, 0, 0, 0]
PICK = {"node": "PickObjDual", "param": {"right": "red_cube", "left": None}, "reason": "", "verify": "held"}
PLACE = {
    "node": "PlaceObjDual",
    "param": {"right": {"object": "red_cube", "target": None, "pose": GOAL}, "left": None},
    "reason": "",
    "verify": "at its goal",
}


def _plan(*steps: dict) -> Plan:
    return Plan.from_dict({"schema": "gfvla.plan/1", "task": "", "steps": list(steps), "final_analysis": ""})


class ScriptedReplay(torch.nn.Module):
    """A stand-in policy: `select_action` returns the scripted right-arm pick and place of red_cube, one command per
    call, computed on the env's world (what a perfect learned policy would output)."""

    def __init__(self, env, arm: str = "right"):
        super().__init__()
        self.env, self.calls, self.arm = env, 0, arm

    def reset(self) -> None:
        from lerobot_env_gfvla.skills import ArmCommands, Goal, pick, place

        w = self.env.world
        self.cmds = ArmCommands(w)
        goal = Goal(np.array(GOAL[:3]), 0.0)

        def both():
            yield from pick(w, self.cmds, self.arm, "red_cube", goal, (), self.env.control_dt)
            yield from place(w, self.cmds, self.arm, "red_cube", lambda: goal, (), self.env.control_dt)

        self.motion = both()

    def select_action(self, batch: dict) -> torch.Tensor:
        assert batch["observation.state"].shape == (1, 14) and batch["task"] == [self.env.task_description]
        self.calls += 1
        next(self.motion, None)
        return torch.as_tensor(self.cmds.action())[None]


def _replay_skills(node_steps: int = 60, arm: str = "right"):
    from lerobot_env_gfvla.env import GfvlaBlocksEnv
    from lerobot_env_gfvla.skill_backends import PolicyDriver, PolicySkills

    env = GfvlaBlocksEnv(TASK, obs_type="agent_pos")
    same = lambda x: x  # noqa: E731  (the stand-in needs no normalization)
    policy = ScriptedReplay(env, arm)
    skills = PolicySkills(
        PolicyDriver(policy, same, same, same, same, ""),
        {"obs_type": "agent_pos"},
        node_steps,
        label="replay",
    )
    return env, policy, skills


def test_a_policy_that_replays_the_scripted_skills_succeeds_through_the_policy_path():
    from lerobot_env_gfvla.execution import execute_plan

    env, policy, skills = _replay_skills()
    try:
        run = execute_plan(_plan(PICK, PLACE), TASK, SEED, env=env, skills=skills)
    finally:
        env.close()
    assert run.success and run.tree_status == "success" and run.failed is None, run.nodes
    assert [(n["status"], n["attempts"]) for n in run.nodes] == [("success", 1), ("success", 1)]
    assert (
        "held by the right gripper" in run.nodes[0]["reason"] and "mm from its goal" in run.nodes[1]["reason"]
    )
    assert run.gsr == 1.0 and run.psr == 1.0
    assert run.skills == {"backend": "policy", "node_steps": 60, "picks_by_the_other_arm": 0}
    assert 10 < policy.calls < 120  # the policy drove the nodes, one call per env step while they ran


def test_the_policy_chooses_the_arm_and_the_tree_follows_it():
    """The plan names the right arm; the policy picks with the left: the pick counts, the place waits on the
    left arm, and the result says how many picks the other arm made."""
    from lerobot_env_gfvla.execution import ExecutionOptions, execute_plan

    env, policy, skills = _replay_skills(arm="left")
    try:
        opts = ExecutionOptions(arm_choice="plan")
        runs = [execute_plan(_plan(PICK, PLACE), TASK, SEED, opts, env=env, skills=skills) for _ in range(2)]
    finally:
        env.close()
    for run in runs:  # counted per run
        assert run.success and [n["arm"] for n in run.nodes] == ["left", "left"], run.nodes
        assert "held by the left gripper" in run.nodes[0]["reason"]
        assert run.skills["picks_by_the_other_arm"] == 1


def test_a_policy_that_never_reaches_the_condition_fails_at_the_node_budget():
    from lerobot_env_gfvla.execution import execute_plan

    env, policy, skills = _replay_skills(node_steps=4)  # the scripted pick needs about 20 steps
    try:
        run = execute_plan(_plan(PICK, PLACE), TASK, SEED, env=env, skills=skills)
    finally:
        env.close()
    assert not run.success and run.tree_status == "failure"
    f = run.failed
    assert (f["step"], f["node"], f["object"], f["arm"], f["attempts"]) == (
        0,
        "PickObjDual",
        "red_cube",
        "right",
        2,
    )
    assert f["reason"].startswith("replay did not reach the node's verify condition within 4 env steps")
    assert "red_cube is not in the right gripper" in f["reason"]
    assert run.nodes[1]["status"] == "not_run" and policy.calls == 8  # two attempts (retry once) of 4 steps


def _tiny_gfvla_checkpoint(path, inputs: dict, action_dim: int = 14):
    """An untrained tiny GF-VLA saved as lerobot-train saves one (config, weights, pre/post processors)."""
    from lerobot.configs import FeatureType, PolicyFeature
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.utils.constants import ACTION

    from lerobot_policy_gfvla import GfvlaConfig
    from lerobot_policy_gfvla.modeling_gfvla import GfvlaPolicy

    cfg = GfvlaConfig(
        device="cpu",
        push_to_hub=False,
        hidden_size=32,
        num_hidden_layers=2,
        num_attention_heads=2,
        intermediate_size=64,
        chunk_size=4,
        n_action_steps=2,
        max_plan_len=64,
        use_graph=False,
        use_cot=False,
    )
    cfg.input_features = {k: PolicyFeature(type=FeatureType[t], shape=s) for k, (t, s) in inputs.items()}
    cfg.output_features = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,))}
    torch.manual_seed(0)
    GfvlaPolicy(cfg).save_pretrained(path)
    for proc in make_pre_post_processors(cfg, dataset_stats=None):
        proc.save_pretrained(path)
    return path


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return _tiny_gfvla_checkpoint(tmp_path_factory.mktemp("ckpt"), {"observation.state": ("STATE", (14,))})


def test_cli_runs_a_gfvla_checkpoint_and_reports_the_failing_node(checkpoint, tmp_path, capsys):
    from gfvla_cli.main import main as gfvla

    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(_plan(PICK, PLACE).to_dict()))
    rc = gfvla(
        [
            "sim",
            "execute-plan",
            str(plan),
            "--task",
            TASK,
            "--seed",
            str(SEED),
            "--skills",
            "policy",
            "--policy-path",
            str(checkpoint),
            "--node-steps",
            "3",
        ]
    )
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    # An untrained policy does not grasp in 3 steps: the pick node fails with its reason after its retry.
    assert rc == 1 and out["success"] is False and out["tree_status"] == "failure"
    assert out["skills"] == {
        "backend": "policy",
        "policy": str(checkpoint),
        "policy_type": "gfvla",
        "dataset_root": None,
        "node_steps": 3,
        "picks_by_the_other_arm": 0,
    }
    assert (out["failed"]["node"], out["failed"]["attempts"]) == ("PickObjDual", 2)
    assert out["failed"]["reason"].startswith(
        "policy gfvla did not reach the node's verify condition within 3"
    )
    assert (
        out["steps"] <= 7
    )  # 2 attempts x 3 steps (+ the step that ends the tree), no homing before a policy
    rc = gfvla(["sim", "execute-plan", str(plan), "--task", TASK, "--seed", str(SEED)])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and out["skills"] == {"backend": "scripted"}


def test_policy_back_end_errors_are_one_line(checkpoint, tmp_path, capsys):
    from gfvla_cli.main import main as gfvla
    from lerobot_env_gfvla.skill_backends import load_policy_skills

    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(_plan(PICK).to_dict()))
    base = ["sim", "execute-plan", str(plan), "--task", TASK]

    def err(args: list[str]) -> str:
        assert gfvla(base + args) == 2
        e = capsys.readouterr().err.strip()
        assert len(e.splitlines()) == 1, e
        return e

    assert "--skills policy needs --policy-path" in err(["--skills", "policy"])
    assert "applies to --skills policy only" in err(["--policy-path", str(checkpoint)])
    assert "not a folder" in err(["--skills", "policy", "--policy-path", str(tmp_path / "nowhere")])
    assert "no config.json" in err(["--skills", "policy", "--policy-path", str(tmp_path)])
    assert "--node-steps 0" in err(
        ["--skills", "policy", "--policy-path", str(checkpoint), "--node-steps", "0"]
    )
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"):
        (bad / f).write_text("{}")
    assert "not a LeRobot policy config" in err(["--skills", "policy", "--policy-path", str(bad)])
    # A policy trained with an observation the env (without --dataset-root) does not give.
    env_state = _tiny_gfvla_checkpoint(
        tmp_path / "env_state",
        {"observation.state": ("STATE", (14,)), "observation.environment_state": ("ENV", (6,))},
    )
    one_line_error(
        GfvlaError,
        lambda: load_policy_skills(env_state, TASK),
        "observation.environment_state",
        "is not among env gfvla_blocks' observations",
        "--dataset-root",
    )
    one_arm = _tiny_gfvla_checkpoint(
        tmp_path / "one_arm", {"observation.state": ("STATE", (14,))}, action_dim=7
    )
    one_line_error(
        GfvlaError, lambda: load_policy_skills(one_arm, TASK), "action has shape (7,)", "takes 14 values"
    )


def test_after_a_policy_driven_tree_succeeds_the_open_grippers_lift_away():
    """A policy's side ends the moment its verify holds, fingers beside the block it let go of; the execution then
    opens and lifts both grippers so that they cannot touch it during the task's hold check."""
    from lerobot_env_gfvla.execution import RETREAT_M, execute_plan

    env, policy, skills = _replay_skills()
    ended, seen = {}, {}
    side = skills.skill

    def recording(ex, outcome, condition):
        seen["ex"] = ex
        yield from side(ex, outcome, condition)
        ended[outcome.node] = {a: ex.cmds.cmd[a].copy() for a in ("left", "right")}

    skills.skill = recording
    try:
        run = execute_plan(_plan(PICK, PLACE), TASK, SEED, env=env, skills=skills)
    finally:
        env.close()
    assert run.success, run.nodes
    at_success, last = ended["PlaceObjDual"], seen["ex"].cmds.cmd  # the commands sent last
    for arm in ("left", "right"):
        assert last[arm][6] > 0.5 and last[arm][6] >= at_success[arm][6] - 1e-9  # opening (1 = open)
        # lifted straight up, towards RETREAT_M higher (the episode may end, successful, before the lift does)
        assert at_success[arm][2] + 0.01 < last[arm][2] <= at_success[arm][2] + RETREAT_M + 1e-9
        np.testing.assert_allclose(last[arm][:2], at_success[arm][:2], atol=1e-9)
