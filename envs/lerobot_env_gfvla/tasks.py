"""Tasks as data: which blocks, where each must end (slots), how success is judged, the instruction.

A task name is `<base>[+<variation>...]`, e.g. `letter_L`, `tower_square+distractor`,
`shape_prism+shifted_camera`. Variations: `distractor` (an extra block nobody needs), `shifted_camera`
(cameras moved and tilted a few cm/deg), `fixed_init` (no per-seed randomization of the initial block poses;
randomized is the default), `no_markers` (blocks without ArUco plates, plain coloured, for marker-free perception;
the palms keep theirs, the motions and the physics are those of the same seed with markers).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from gfvla_data.errors import GfvlaError
from lerobot_env_gfvla.blocks import SHAPE_WORDS, SHAPES, BlockSpec
from lerobot_env_gfvla.scene import DEFAULT_CAMERAS, BlockPlacement, CameraSpec

VARIATIONS = ("distractor", "shifted_camera", "fixed_init", "no_markers")
DEG = np.pi / 180


@dataclass(frozen=True)
class Slot:
    """Where a block must end: position of its centre and yaw (roll = pitch = 0), plus the block the placement
    relates to (on top of / next to; the e_oo target), if any."""

    block: str
    pos: tuple[float, float, float]
    yaw: float = 0.0
    ref: str | None = None


@dataclass(frozen=True)
class TaskSpec:
    name: str
    family: str
    instruction: str
    blocks: tuple[BlockSpec, ...]
    slots: tuple[Slot, ...]  # in execution order: the plan follows it
    check: str = "slots"  # slots | location | next_to | on_top (see success.py)
    pos_tol: float = 0.02  # m
    yaw_tol: float = 10 * DEG  # rad; None-like 'ignore' is yaw_tol >= pi
    hold_s: float = 0.5  # the goal must hold this long (towers: 1 s standing)
    single_arm: bool = False
    max_steps: int = 0  # env steps at 5 Hz; 0 = derived from the number of blocks


@dataclass
class Layout:
    """A task instantiated for one seed: initial poses, goal slots, cameras."""

    task: TaskSpec
    variations: tuple[str, ...]
    seed: int
    placements: list[BlockPlacement]
    slots: tuple[Slot, ...]
    cameras: tuple[CameraSpec, ...]
    distractor: str | None = None

    @property
    def block_markers(self) -> bool:
        """Whether the blocks carry ArUco plates (every variation but `no_markers`)."""
        return "no_markers" not in self.variations

    @property
    def name(self) -> str:
        return "+".join((self.task.name, *self.variations))

    @property
    def max_steps(self) -> int:
        return self.task.max_steps or 60 + 60 * len(self.slots)  # the expert needs ~50 steps (10 s) per block


def _z(shape: str, base: float = 0.0) -> float:
    return base + SHAPES[shape].half[2]


def _b(spec: str) -> BlockSpec:
    color, shape = spec.split("_")
    return BlockSpec(color, shape)


def _letter(blocks: list[tuple[str, float, float, float]], ax: float, ay: float) -> list[Slot]:
    """Slots of a letter from (block id, x, y, yaw_deg) relative to its anchor; each slot relates to the previous."""
    out, prev = [], None
    for bid, x, y, yaw in blocks:
        out.append(Slot(bid, (ax + x, ay + y, _z(bid.split("_")[1])), yaw * DEG, prev))
        prev = bid
    return out


# Letter shapes in the table plane (x right, y away), metres; >= 1 cm between blocks.
LETTERS = {
    "L": [("cuboid", 0.0, 0.075, 90.0), ("cube", 0.0, -0.01, 0.0), ("cuboid", 0.085, -0.01, 0.0)],
    "V": [("cube", 0.0, -0.01, 0.0), ("cuboid", -0.05, 0.085, 110.0), ("cuboid", 0.05, 0.085, 70.0)],
    "R": [
        ("cuboid", 0.0, 0.05, 90.0),
        ("cuboid", 0.0, 0.16, 90.0),
        ("cube", 0.065, 0.16, 0.0),
        ("cuboid", 0.085, 0.035, -56.3),
    ],
    "M": [
        ("cuboid", -0.13, 0.06, 90.0),
        ("cuboid", -0.05, 0.07, -70.0),
        ("cuboid", 0.05, 0.07, 70.0),
        ("cuboid", 0.13, 0.06, 90.0),
    ],
}
_PALETTE = ("red", "blue", "green", "yellow", "orange", "cyan", "pink", "brown")


def _letter_task(
    letters: str, anchors: list[tuple[float, float]]
) -> tuple[tuple[BlockSpec, ...], tuple[Slot, ...]]:
    slots: list[Slot] = []
    counts: dict[str, int] = {}
    for letter, (ax, ay) in zip(letters, anchors):
        named = []
        for shape, x, y, yaw in LETTERS[letter]:
            k = counts.get(shape, 0)
            counts[shape] = k + 1
            named.append((f"{_PALETTE[k]}_{shape}", x, y, yaw))
        slots += _letter(named, ax, ay)
    return tuple(_b(s.block) for s in slots), tuple(slots)


def _registry() -> dict[str, TaskSpec]:
    t: dict[str, TaskSpec] = {}
    # Experiment III families. Shape generalization: all three shapes present, one is named.
    trio = (_b("red_cube"), _b("blue_cuboid"), _b("green_prism"))
    for shape, target in (("cube", (0.12, 0.12)), ("cuboid", (-0.12, 0.14)), ("prism", (0.0, 0.16))):
        bid = next(b.id for b in trio if b.shape == shape)
        t[f"shape_{shape}"] = TaskSpec(
            f"shape_{shape}",
            "shape_generalization",
            f"Pick up the {SHAPE_WORDS[shape]} and place it at x = {target[0]:.2f} m, y = {target[1]:.2f} m.",
            trio,
            (Slot(bid, (*target, _z(shape))),),
            check="location",
            yaw_tol=np.pi,
        )
    t["spatial_next_to"] = TaskSpec(
        "spatial_next_to",
        "spatial_relation",
        "Place the long block next to the square block.",
        (_b("blue_cuboid"), _b("red_cube"), _b("green_prism")),
        (Slot("blue_cuboid", (0.0, 0.0, 0.0), 0.0, "red_cube"),),
        check="next_to",
    )  # slot chosen per seed
    t["pose_6d"] = TaskSpec(
        "pose_6d",
        "absolute_pose",
        "Place the long block at x = 0.05 m, y = 0.12 m, z = 0.025 m, roll 0, pitch 0, yaw 45 degrees.",
        (_b("blue_cuboid"), _b("red_cube")),
        (Slot("blue_cuboid", (0.05, 0.12, 0.025), 45 * DEG),),
    )
    t["relative_above"] = TaskSpec(
        "relative_above",
        "relative_pose",
        "Place the triangle block intersecting the cube from above.",
        (_b("green_prism"), _b("red_cube")),
        (Slot("green_prism", (0.0, 0.0, 0.0), 0.0, "red_cube"),),
        check="on_top",
        pos_tol=0.015,
    )
    # The paper's assemblies.
    t["single_hand_move"] = TaskSpec(
        "single_hand_move",
        "single_hand",
        "Move the red block to the marked spot with one hand.",
        (_b("red_cube"),),
        (Slot("red_cube", (0.08, 0.1, 0.025)),),
        check="location",
        yaw_tol=np.pi,
        single_arm=True,
    )
    for letter, ax in (("L", -0.05), ("V", 0.0), ("R", -0.04), ("M", 0.0)):
        blocks, slots = _letter_task(letter, [(ax, 0.04)])
        t[f"letter_{letter}"] = TaskSpec(
            f"letter_{letter}", "letters", f"Build the letter {letter} with the blocks.", blocks, slots
        )
    blocks, slots = _letter_task("VLM", [(-0.30, 0.06), (-0.17, 0.06), (0.16, 0.06)])
    t["letters_VLM"] = TaskSpec("letters_VLM", "letters", "Spell VLM with the blocks.", blocks, slots)
    y = 0.12
    t["tower_square"] = TaskSpec(
        "tower_square",
        "towers",
        "Stack the three square blocks into a tower.",
        (_b("red_cube"), _b("blue_cube"), _b("green_cube")),
        (
            Slot("red_cube", (0.0, y, 0.025)),
            Slot("blue_cube", (0.0, y, 0.075), 0.0, "red_cube"),
            Slot("green_cube", (0.0, y, 0.125), 0.0, "blue_cube"),
        ),
        hold_s=1.0,
    )
    t["tower_asymmetric"] = TaskSpec(
        "tower_asymmetric",
        "towers",
        "Stack the square block on one end of the long block and put the triangle block on top.",
        (_b("blue_cuboid"), _b("red_cube"), _b("green_prism")),
        (
            Slot("blue_cuboid", (0.0, y, 0.025)),
            Slot("red_cube", (0.025, y, 0.075), 0.0, "blue_cuboid"),
            Slot("green_prism", (0.025, y, 0.12), 0.0, "red_cube"),
        ),
        hold_s=1.0,
    )
    side = 0.07  # 2 cm between base cubes: the finger pads (1 cm thick) need the room
    h = side * np.sqrt(3) / 2
    t["tower_triangular_base"] = TaskSpec(
        "tower_triangular_base",
        "towers",
        "Put three square blocks in a triangle and stack the fourth on top of them.",
        (_b("red_cube"), _b("blue_cube"), _b("green_cube"), _b("yellow_cube")),
        (
            Slot("red_cube", (-side / 2, y - h / 3, 0.025)),
            Slot("blue_cube", (side / 2, y - h / 3, 0.025), 0.0, "red_cube"),
            Slot("green_cube", (0.0, y + 2 * h / 3, 0.025), 0.0, "blue_cube"),
            Slot("yellow_cube", (0.0, y, 0.075), 0.0, "green_cube"),
        ),
        hold_s=1.0,
    )
    return t


TASKS: dict[str, TaskSpec] = _registry()
FAMILIES: dict[str, list[str]] = {}
for _name, _spec in TASKS.items():
    FAMILIES.setdefault(_spec.family, []).append(_name)

# Start positions in front of the robot (y < 0), 6 x 2 grid; per-seed jitter and yaw noise.
_START_X = (-0.35, -0.21, -0.07, 0.07, 0.21, 0.35)
_START_Y = (-0.10, -0.22)
DISTRACTOR = BlockSpec("purple", "prism")


def parse_task(name: str) -> tuple[TaskSpec, tuple[str, ...]]:
    base, *variations = str(name).split("+")
    if base not in TASKS:
        raise GfvlaError(
            f"unknown task {base!r}; choose one of {sorted(TASKS)} (optionally +{'/+'.join(VARIATIONS)})"
        )
    for v in variations:
        if v not in VARIATIONS:
            raise GfvlaError(f"unknown variation {v!r} in task {name!r}; variations are {list(VARIATIONS)}")
    return TASKS[base], tuple(variations)


def _shift_camera(c: CameraSpec, rng: np.random.Generator) -> CameraSpec:
    dp = rng.uniform(-1, 1, 3) * (0.05, 0.05, 0.04)
    dl = rng.uniform(-1, 1, 3) * (0.04, 0.04, 0.0)
    return dataclasses.replace(c, pos=tuple(np.add(c.pos, dp)), lookat=tuple(np.add(c.lookat, dl)))


def make_layout(name: str, seed: int) -> Layout:
    task, variations = parse_task(name)
    rng = np.random.default_rng(seed)
    blocks = list(task.blocks)
    distractor = None
    if "distractor" in variations:
        blocks.append(DISTRACTOR)
        distractor = DISTRACTOR.id
    cells = [(x, y) for y in _START_Y for x in _START_X]
    randomize = "fixed_init" not in variations
    order = rng.permutation(len(cells)) if randomize else np.arange(len(cells))
    # Keep starts spread: with few blocks pick from the whole grid.
    placements = []
    for i, b in enumerate(blocks):
        x, y = cells[int(order[i])]
        yaw = 0.0
        if randomize:
            x, y = x + rng.uniform(-0.01, 0.01), y + rng.uniform(-0.01, 0.01)
            yaw = rng.uniform(-25, 25) * DEG
        placements.append(BlockPlacement(b, (x, y, SHAPES[b.shape].half[2] + 0.0005), (0.0, 0.0, yaw)))
    slots = task.slots
    if task.check in ("next_to", "on_top"):
        # The reference block (the cube) sits in the open work area, where the relation is built around it.
        ref_id = task.slots[0].ref
        k = next(i for i, p in enumerate(placements) if p.block.id == ref_id)
        rx, ry = (rng.uniform(-0.12, 0.12), rng.uniform(0.06, 0.14)) if randomize else (0.0, 0.1)
        ryaw = rng.uniform(-30, 30) * DEG if randomize else 0.0
        placements[k] = BlockPlacement(placements[k].block, (rx, ry, 0.0255), (0.0, 0.0, ryaw))
        mover = next(p for p in placements if p.block.id == task.slots[0].block)
        if task.check == "next_to":
            side = (
                1.0 if mover.pos[0] > rx else -1.0
            )  # beside the cube, on the side the long block comes from
            off = np.array([np.cos(ryaw), np.sin(ryaw)]) * 0.085 * side
            slots = (dataclasses.replace(task.slots[0], pos=(rx + off[0], ry + off[1], 0.025), yaw=ryaw),)
        else:
            slots = (dataclasses.replace(task.slots[0], pos=(rx, ry, 0.05 + 0.02), yaw=ryaw),)
    cameras = DEFAULT_CAMERAS
    if "shifted_camera" in variations:
        crng = np.random.default_rng(seed + 7919)
        cameras = tuple(_shift_camera(c, crng) for c in DEFAULT_CAMERAS)
    return Layout(task, variations, seed, placements, slots, cameras, distractor)
