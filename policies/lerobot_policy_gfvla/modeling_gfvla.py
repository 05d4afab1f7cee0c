"""`GfvlaPolicy`: GF-VLA as a LeRobot policy.

One causal sequence per sample through one backbone:

    [state] [environment state] [graph tokens x N] [image tokens per camera] [instruction bytes] |
    [plan start] [plan bytes] [end] | [action queries x chunk_size]

With `action_plan=steps` the action head's sequence has one token per plan node in place of the plan bytes
(`plan_steps.py`); the plan head's is the same.

The plan head (adapter `plan`) is a next-token loss on the plan part only; the action head (adapter `action`) reads
the outputs at the action queries, which see everything before them: graph, images, state, instruction and the plan
(the dataset's plan in training, the plan the head generated at evaluation). Padding may sit inside the sequence;
it is masked out of attention and does not count towards positions.
"""

from __future__ import annotations

import logging
from collections import deque

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import (
    ACTION,
    OBS_ENV_STATE,
    OBS_LANGUAGE_ATTENTION_MASK,
    OBS_LANGUAGE_TOKENS,
    OBS_STATE,
)
from torch import Tensor, nn

from gfvla_dataset.stats_guard import GUARDED_INPUTS, guard_stats
from lerobot_policy_gfvla import action_frames, byte_tokens
from lerobot_policy_gfvla.backbone_gfvla import ACTION_ADAPTER, PLAN_ADAPTER, SHARED_ADAPTER, Backbone
from lerobot_policy_gfvla.configuration_gfvla import GfvlaConfig
from lerobot_policy_gfvla.distributed_exit import hold_process_group_until_exit
from lerobot_policy_gfvla.errors import GfvlaPolicyError
from lerobot_policy_gfvla.graph_tokens import SCENE_GRAPH_KEY, GraphTokenizer
from lerobot_policy_gfvla.image_stem import ImageStem
from lerobot_policy_gfvla.plan_steps import PlanStepFeatures, PlanStepTokens, pad_rows, plan_object_names
from lerobot_policy_gfvla.plan_targets import (
    PLAN_COLUMN,
    PlanParseStats,
    check_plan_lengths,
    parse_plan,
    read_episode_plans,
)

log = logging.getLogger(__name__)

PEFT_REFUSAL = (
    "--peft.* is not supported with --policy.type=gfvla: GF-VLA's heads carry their own LoRA adapters "
    "(plan, action); drop the --peft options and size them with --policy.lora_r / "
    "--policy.lora_target_modules"
)


class GfvlaPolicy(PreTrainedPolicy):
    config_class = GfvlaConfig
    name = "gfvla"

    def __init__(self, config: GfvlaConfig, dataset_meta=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        hold_process_group_until_exit()  # a gloo rank must not hang on exit (see distributed_exit)
        if dataset_meta is not None:
            expected = config.control_fps * config.action_stride
            if int(dataset_meta.fps) != expected:
                raise GfvlaPolicyError(
                    f"the dataset is {dataset_meta.fps} fps but --policy.control_fps={config.control_fps} x "
                    f"--policy.action_stride={config.action_stride} = {expected}; for 30 fps data pass "
                    f"--policy.action_stride={max(1, round(dataset_meta.fps / config.control_fps))}, or convert "
                    f"at the control rate with --fps {config.control_fps}"
                )
        self.backbone = Backbone(config)
        h = self.backbone.hidden_size
        self.state_proj = nn.Linear(config.input_features[OBS_STATE].shape[0], h)
        env_dim = config.env_state_dim()
        self.env_state_proj = nn.Linear(env_dim, h) if env_dim else None
        self.graph = GraphTokenizer(config.graph_num_entities, h) if config.use_graph else None
        self.cameras = sorted(config.image_features)
        self.image_stem = (
            ImageStem(
                h, config.image_height, config.image_width, config.image_token_rows, config.image_token_cols
            )
            if self.cameras
            else None
        )
        self.camera_embed = nn.Parameter(torch.zeros(len(self.cameras), h)) if self.cameras else None
        self.action_queries = nn.Parameter(torch.randn(config.chunk_size, h) * 0.02)
        self.action_out = nn.Linear(h, config.output_features[ACTION].shape[0])
        self.object_frames = config.action_frame == "object"
        if self.object_frames:
            self._init_object_frames(config, dataset_meta, h)
        # Counts optimizer steps; saved with the weights so that --resume continues the head schedule.
        self.register_buffer("train_step", torch.zeros((), dtype=torch.long), persistent=True)
        self.plans: dict[int, list[int]] = {}
        texts = {}
        if config.use_cot and dataset_meta is not None:
            texts = read_episode_plans(dataset_meta.root, config.plan_fields)
            check_plan_lengths(texts, config.max_plan_len)
            self.plans = self._plan_ids(texts)
        self.plan_steps = config.use_cot and config.action_plan == "steps"
        if self.plan_steps:
            self._init_plan_steps(config, texts, h)
        self.plan_stats = PlanParseStats()
        self.reset()

    def _init_object_frames(self, config: GfvlaConfig, dataset_meta, h: int) -> None:
        """Object tokens, the frame head, the statistics that turn normalized inputs back into metres (the
        normalizer's own, guarded the same way; saved with the weights) and, for training, each frame's labels."""
        k = config.env_state_dim() // action_frames.POSE_DIMS
        self.num_objects = k
        self.object_proj = nn.Linear(action_frames.OBJECT_TOKEN_DIMS, h)
        self.object_embed = nn.Parameter(torch.zeros(k, h))
        self.frame_out = nn.Linear(h, 2 * (k + 1))
        dims = {OBS_STATE: 14, OBS_ENV_STATE: config.env_state_dim(), ACTION: 14}
        stats = getattr(dataset_meta, "stats", None) if dataset_meta is not None else None
        if stats is not None and config.input_std_floor:
            keys = [key for key in GUARDED_INPUTS if key in config.input_features]
            stats, _ = guard_stats(stats, floor=config.input_std_floor, keys=keys)
        for key, n in dims.items():
            mean, std = torch.zeros(n), torch.ones(n)
            if stats is not None and key in stats:
                mean = torch.as_tensor(stats[key]["mean"], dtype=torch.float32).reshape(n)
                std = torch.as_tensor(stats[key]["std"], dtype=torch.float32).reshape(n)
            name = key.replace(".", "_")
            self.register_buffer(f"{name}_mean", mean, persistent=True)
            self.register_buffer(f"{name}_std", std, persistent=True)
        self.focus: Tensor | None = None
        if dataset_meta is not None:
            features = dataset_meta.features
            objects = [
                n.rsplit(".", 1)[0] for n in features[OBS_ENV_STATE]["names"][:: action_frames.POSE_DIMS]
            ]
            arms = [n.split("_", 1)[0] for n in features[OBS_STATE]["names"][:: action_frames.ARM_DIMS]]
            index, labels = action_frames.read_focus_labels(dataset_meta.root, objects, arms)
            dense = torch.full((int(index.max()) + 1, 2), -100, dtype=torch.long)
            dense[torch.as_tensor(index)] = torch.as_tensor(labels)
            self.focus = dense

    def _init_plan_steps(self, config: GfvlaConfig, texts: dict[int, str], h: int) -> None:
        """The node tokens' layer and, for training, each episode's node rows; the object vocabulary is the
        training plans' names, kept in the config so that a checkpoint reads generated plans without its data."""
        plans = {}
        for ep, text in texts.items():
            plan, err = parse_plan(text)
            if plan is None:
                raise GfvlaPolicyError(f"episode {ep}'s plan does not parse ({err}); reconvert the dataset")
            plans[ep] = plan
        if plans and not config.plan_objects:
            config.plan_objects = plan_object_names(plans.values())
        self.step_features = PlanStepFeatures(config.plan_objects)
        self.step_tokens = PlanStepTokens(self.step_features.dim, h)
        self.step_rows = {ep: self.step_features.rows(p, f"episode {ep}'s plan") for ep, p in plans.items()}

    def _unnormalized(self, batch: dict[str, Tensor], key: str) -> Tensor:
        name = key.replace(".", "_")
        mean, std = getattr(self, f"{name}_mean"), getattr(self, f"{name}_std")
        return batch[key].float() * (std + action_frames.EPS) + mean

    def _frames(self, batch: dict[str, Tensor]) -> action_frames.Frames:
        objects = self._unnormalized(batch, OBS_ENV_STATE).reshape(
            -1, self.num_objects, action_frames.POSE_DIMS
        )
        return action_frames.Frames.build(objects, self.action_mean, self.action_std)

    def _frame_logits(self, hidden: Tensor) -> Tensor:
        """(B, chunk, 2, K + 1): per predicted step and arm, which frame its target is in."""
        q = hidden[:, -self.config.chunk_size :]
        return self.frame_out(q).reshape(q.shape[0], q.shape[1], 2, self.num_objects + 1)

    # ------------------------------------------------------------------------------------------------------
    # LeRobot's interface.

    def get_optim_params(self) -> list[Tensor]:
        return [p for p in self.parameters() if p.requires_grad]

    def reset(self) -> None:
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)
        # Generated once per episode: the plan as the action head reads it (byte ids or node rows, and a mask).
        self._episode_plan: tuple[Tensor, Tensor] | None = None
        self.last_generated_plans: list[str] = []
        self.last_parsed_plans: list = []

    def update(self) -> None:
        self.train_step += 1

    def wrap_with_peft(self, peft_config=None, peft_cli_overrides: dict | None = None):
        raise GfvlaPolicyError(PEFT_REFUSAL)

    def _validate_peft_config(self, peft_config) -> None:
        raise GfvlaPolicyError(PEFT_REFUSAL)

    @property
    def plan_info(self) -> dict:
        """Generated plans and parse failures so far (also logged once per failed episode)."""
        return self.plan_stats.to_dict()

    def heads_for_step(self) -> tuple[str, ...]:
        """The sub-losses computed in this forward: both outside training, with `joint`, or alternating."""
        if not self.config.use_cot:
            return ("action",)
        if not self.training or self.config.head_schedule == "joint":
            return ("plan", "action")
        return ("plan",) if int(self.train_step) % self.config.plan_every == 0 else ("action",)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        heads = self.heads_for_step()
        ctx, ctx_mask = self._context(batch)
        plan_ids = plan_mask = None
        if self.config.use_cot:
            plan_ids, plan_mask = self._plan_targets(batch, ctx.device)
        plan = None  # the plan bytes embedded, where a pass reads them
        if plan_ids is not None and ("plan" in heads or not self.plan_steps):
            plan = (self.backbone.embed(plan_ids), plan_mask)
        losses: dict[str, Tensor] = {}
        if not self.config.dual_head and len(heads) == 2 and not self.plan_steps:
            # One shared adapter reading the plan bytes: one pass gives both sub-losses.
            hidden = self._run(SHARED_ADAPTER, ctx, ctx_mask, plan, with_queries=True)
            losses["plan"] = self._plan_loss(hidden, ctx.shape[1], plan_ids, plan_mask)
            losses.update(self._action_loss(hidden, batch))
        else:
            if "plan" in heads:
                hidden = self._run(self._adapter(PLAN_ADAPTER), ctx, ctx_mask, plan, with_queries=False)
                losses["plan"] = self._plan_loss(hidden, ctx.shape[1], plan_ids, plan_mask)
            if "action" in heads:
                if self.plan_steps:
                    plan = self._step_tokens(self._training_step_rows(batch, ctx.device))
                hidden = self._run(self._adapter(ACTION_ADAPTER), ctx, ctx_mask, plan, with_queries=True)
                losses.update(self._action_loss(hidden, batch))
        loss = sum(losses.values())
        out = {f"{k}_loss": float(v.detach()) for k, v in losses.items()}
        out["train_step"] = int(self.train_step)
        return loss, out

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """(B, chunk_size, action_dim) normalized actions; the plan is generated on the first call of an episode."""
        ctx, ctx_mask = self._context(batch)
        plan = None
        if self.config.use_cot:
            if self._episode_plan is None or self._episode_plan[0].shape[0] != ctx.shape[0]:
                self._episode_plan = self.generate_plan(ctx, ctx_mask)
                if self.plan_steps:
                    self._episode_plan = self._generated_step_rows(ctx.device)
            if self.plan_steps:
                plan = self._step_tokens(self._episode_plan)
            else:
                plan = (self.backbone.embed(self._episode_plan[0]), self._episode_plan[1])
        hidden = self._run(self._adapter(ACTION_ADAPTER), ctx, ctx_mask, plan, with_queries=True)
        pred = self.action_out(hidden[:, -self.config.chunk_size :])
        if self.object_frames:
            pred = self._frames(batch).to_world(pred, self._frame_logits(hidden).argmax(-1))
        return pred

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        if not self._action_queue:
            chunk = self.predict_action_chunk(batch)[:, : self.config.n_action_steps]
            self._action_queue.extend(chunk.transpose(0, 1))
        return self._action_queue.popleft()

    # ------------------------------------------------------------------------------------------------------
    # The plan head at evaluation.

    @torch.no_grad()
    def generate_plan_texts(self, batch: dict[str, Tensor]) -> list[str]:
        """The plan text the LLM head generates for each sample of a preprocessed batch, without the action head
        (what planning is scored on). Each text is parsed and counted in `plan_info`, as in a rollout."""
        if not self.config.use_cot:
            raise GfvlaPolicyError(
                "this policy was trained with --policy.use_cot=false: it has no plan head, so "
                "there is no plan to generate"
            )
        ctx, ctx_mask = self._context(batch)
        self.generate_plan(ctx, ctx_mask)
        return list(self.last_generated_plans)

    @torch.no_grad()
    def generate_plan(self, ctx: Tensor, ctx_mask: Tensor) -> tuple[Tensor, Tensor]:
        """Greedy decoding of the plan after the context; every generated plan is parsed and counted. Returns the
        plan segment as the action head reads it (start, bytes, end; padded)."""
        self.backbone.use(self._adapter(PLAN_ADAPTER))
        b, dev = ctx.shape[0], ctx.device
        start = torch.full((b, 1), byte_tokens.PLAN_START_ID, dtype=torch.long, device=dev)
        mask = torch.cat([ctx_mask, torch.ones((b, 1), dtype=torch.bool, device=dev)], dim=1)
        positions = (mask.long().cumsum(-1) - 1).clamp(min=0)
        hidden, cache = self.backbone.hidden(
            torch.cat([ctx, self.backbone.embed(start)], dim=1), mask, positions, use_cache=True
        )
        next_pos = positions[:, -1:] + 1
        done = torch.zeros(b, dtype=torch.bool, device=dev)
        generated: list[Tensor] = []
        for _ in range(self.config.max_plan_len + 1):
            tok = self.backbone.logits(hidden[:, -1]).argmax(-1)
            tok = torch.where(done, torch.full_like(tok, byte_tokens.PAD_ID), tok)
            generated.append(tok)
            fed = ~done
            done = done | (tok == byte_tokens.EOS_ID)
            if bool(done.all()):
                break
            mask = torch.cat([mask, fed[:, None]], dim=1)
            hidden, cache = self.backbone.hidden(
                self.backbone.embed(tok[:, None]), mask, next_pos, past_key_values=cache, use_cache=True
            )
            next_pos = next_pos + fed[:, None].long()
        ids = torch.stack(generated, dim=1).tolist()
        segments, texts, parsed = [], [], []
        for row in ids:
            body = row[: row.index(byte_tokens.EOS_ID)] if byte_tokens.EOS_ID in row else row
            texts.append(byte_tokens.decode(body))
            parsed.append(self.plan_stats.record(texts[-1]))
            segments.append([byte_tokens.PLAN_START_ID, *body, byte_tokens.EOS_ID])
        self.last_generated_plans = texts
        self.last_parsed_plans = parsed
        seg_ids, seg_mask = byte_tokens.pad_right(segments)
        return seg_ids.to(dev), seg_mask.to(dev)

    # ------------------------------------------------------------------------------------------------------
    # Sequence assembly and the two losses.

    def _adapter(self, head: str) -> str:
        return head if self.config.dual_head else SHARED_ADAPTER

    def _context(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Context tokens (B, T, h) and their mask (B, T): state first, so position 0 is never padding."""
        state = batch[OBS_STATE].float()
        b, dev = state.shape[0], state.device
        parts = [self.state_proj(state)[:, None]]
        masks = [torch.ones((b, 1), dtype=torch.bool, device=dev)]
        if self.env_state_proj is not None:
            parts.append(self.env_state_proj(batch[OBS_ENV_STATE].float())[:, None])
            masks.append(torch.ones((b, 1), dtype=torch.bool, device=dev))
        if self.object_frames:
            objects = self._unnormalized(batch, OBS_ENV_STATE).reshape(b, self.num_objects, -1)
            feats = action_frames.object_tokens_input(objects, self._unnormalized(batch, OBS_STATE))
            parts.append(self.object_proj(feats) + self.object_embed)
            masks.append(torch.ones((b, self.num_objects), dtype=torch.bool, device=dev))
        if self.graph is not None:
            if SCENE_GRAPH_KEY not in batch:
                raise GfvlaPolicyError(
                    f"the observation has no {SCENE_GRAPH_KEY}, which this policy was trained "
                    "with; use an env that provides it, or train with --policy.use_graph=false"
                )
            tokens, mask = self.graph(batch[SCENE_GRAPH_KEY])
            parts.append(tokens)
            masks.append(mask)
        for i, cam in enumerate(self.cameras):
            tokens = self.image_stem(batch[cam]) + self.camera_embed[i]
            parts.append(tokens)
            masks.append(torch.ones(tokens.shape[:2], dtype=torch.bool, device=dev))
        if OBS_LANGUAGE_TOKENS not in batch:
            raise GfvlaPolicyError(
                f"the batch has no {OBS_LANGUAGE_TOKENS}: run it through the policy's "
                "preprocessor (make_gfvla_pre_post_processors), which tokenizes the task"
            )
        parts.append(self.backbone.embed(batch[OBS_LANGUAGE_TOKENS].long()))
        masks.append(batch[OBS_LANGUAGE_ATTENTION_MASK].bool())
        return torch.cat(parts, dim=1), torch.cat(masks, dim=1)

    @staticmethod
    def _plan_ids(plans: dict[int, str]) -> dict[int, list[int]]:
        return {
            ep: [byte_tokens.PLAN_START_ID, *byte_tokens.encode(text), byte_tokens.EOS_ID]
            for ep, text in plans.items()
        }

    def _plan_targets(self, batch: dict[str, Tensor], device) -> tuple[Tensor, Tensor]:
        if not self.plans:
            raise GfvlaPolicyError(
                "no plan targets: the policy was built without the training dataset's metadata "
                "(make_policy passes it); or pass --policy.use_cot=false"
            )
        episodes = batch["episode_index"].reshape(-1).tolist()
        missing = sorted({int(e) for e in episodes if int(e) not in self.plans})
        if missing:
            raise GfvlaPolicyError(
                f"episodes {missing[:5]} have no plan in the dataset's {PLAN_COLUMN} column; "
                "reconvert them with gfvla, or pass --policy.use_cot=false"
            )
        longest = max(len(self.plans[int(e)]) for e in episodes) - 2
        if longest > self.config.max_plan_len:  # plans set after construction (tests, callers of _plan_ids)
            raise GfvlaPolicyError(
                f"a plan in the dataset is {longest} bytes, over --policy.max_plan_len="
                f"{self.config.max_plan_len}; raise it, or use --policy.plan_fields=compact"
            )
        ids, mask = byte_tokens.pad_right([self.plans[int(e)] for e in episodes])
        return ids.to(device), mask.to(device)

    def _training_step_rows(self, batch: dict[str, Tensor], device) -> tuple[Tensor, Tensor]:
        episodes = batch["episode_index"].reshape(-1).tolist()
        rows, mask = pad_rows([self.step_rows[int(e)] for e in episodes], self.step_features.dim)
        return rows.to(device), mask.to(device)

    def _generated_step_rows(self, device) -> tuple[Tensor, Tensor]:
        """Node rows of the plans just generated. A plan that did not parse (counted and warned by plan_stats),
        or that has nodes the rows cannot hold (warned here), gives the action head no plan tokens."""
        rows = []
        for plan in self.last_parsed_plans:
            try:
                rows.append(self.step_features.rows(plan, "generated plan") if plan is not None else None)
            except GfvlaPolicyError as exc:
                log.warning("GF-VLA: the action head gets no plan tokens: %s", exc)
                rows.append(None)
        empty = torch.zeros(0, self.step_features.dim)
        out, mask = pad_rows([empty if r is None else r for r in rows], self.step_features.dim)
        return out.to(device), mask.to(device)

    def _step_tokens(self, rows_mask: tuple[Tensor, Tensor]) -> tuple[Tensor, Tensor]:
        rows, mask = rows_mask
        return self.step_tokens(rows.to(self.step_tokens.proj.weight.dtype)), mask

    def _run(
        self,
        adapter: str,
        ctx: Tensor,
        ctx_mask: Tensor,
        plan: tuple[Tensor, Tensor] | None,
        with_queries: bool,
    ) -> Tensor:
        """The backbone over context, plan (embedded bytes or node tokens, with their mask) and, for the action
        head, the action queries."""
        self.backbone.use(adapter)
        parts, masks = [ctx], [ctx_mask]
        if plan is not None:
            parts.append(plan[0].to(ctx.dtype))
            masks.append(plan[1])
        if with_queries:
            b = ctx.shape[0]
            parts.append(self.action_queries[None].expand(b, -1, -1).to(ctx.dtype))
            masks.append(torch.ones((b, self.config.chunk_size), dtype=torch.bool, device=ctx.device))
        hidden, _ = self.backbone.hidden(torch.cat(parts, dim=1), torch.cat(masks, dim=1))
        return hidden

    def _plan_loss(self, hidden: Tensor, ctx_len: int, plan_ids: Tensor, plan_mask: Tensor) -> Tensor:
        """Next-token cross-entropy on the plan bytes and its end token only (the context is never a target)."""
        n = plan_ids.shape[1]
        logits = self.backbone.logits(hidden[:, ctx_len : ctx_len + n - 1])
        labels = plan_ids[:, 1:].masked_fill(~plan_mask[:, 1:], -100)
        return F.cross_entropy(
            logits.reshape(-1, logits.shape[-1]).float(), labels.reshape(-1), ignore_index=-100
        )

    def _action_loss(self, hidden: Tensor, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """L1 on the action chunk (in each arm's labelled frame with object frames, plus the frame head's
        cross-entropy), padded steps left out."""
        pred = self.action_out(hidden[:, -self.config.chunk_size :])
        target = batch[ACTION]
        if target.dim() == 2:
            target = target[:, None]
        pad = batch.get(f"{ACTION}_is_pad")
        keep = torch.ones(pred.shape[:2], device=pred.device) if pad is None else (~pad.bool()).float()
        losses = {}
        if self.object_frames:
            labels = self._focus_labels(batch, pred.shape[1])
            keep = keep * (labels >= 0).all(-1).float()
            frame = labels.clamp(min=0)
            target = self._frames(batch).to_frame(target, frame)
            ce = F.cross_entropy(self._frame_logits(hidden).flatten(0, 2), frame.flatten(), reduction="none")
            losses["frame"] = (ce.reshape(keep.shape[0], -1, 2).mean(-1) * keep).sum() / keep.sum().clamp(
                min=1.0
            )
        l1 = (pred - target).abs().mean(-1)
        losses["action"] = (l1 * keep).sum() / keep.sum().clamp(min=1.0)
        return losses

    def _focus_labels(self, batch: dict[str, Tensor], steps: int) -> Tensor:
        """(B, steps, 2) frame labels of the chunk's frames, from the dataset's global frame `index`."""
        if self.focus is None or "index" not in batch:
            raise GfvlaPolicyError(
                "--policy.action_frame=object trains on labels read from the training dataset, which this "
                "policy was built without (make_policy passes its metadata); or use --policy.action_frame=world"
            )
        stride = self.config.action_stride
        index = batch["index"].reshape(-1, 1).long().cpu() + torch.arange(steps)[None] * stride
        labels = self.focus[index.clamp(max=self.focus.shape[0] - 1)]
        return labels.to(batch["index"].device)
