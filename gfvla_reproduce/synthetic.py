"""Synthetic track sets with exact ground-truth relations, for tests, the example and benchmarks.

A demo is a script per hand (`Reach`, `Hold`, `Carry`) on a table-top scene; positions follow minimum-jerk
profiles. Ground truth comes from the script itself, not from the engine:

* **Coupled-Motion** hand -> block for every frame of a `Carry` (hand and block move together);
* **Docked** hand -> block from the end of the carry until the hand is farther than `ho_distance_m` from the block
  (instantaneous distance), takes the block up again, or the other hand starts moving it (a handover);
* **E-OO** carried block -> the block it is placed at (`Carry.place_near`), from the last time the carried block
  comes within `oo_distance_m` of it until the hand's HO relation ends;
* **T-OO** carried block -> the nearest other block within `oo_distance_m` at any other frame of an HO relation
  (incidental pass-bys);
* subtasks: one per carry, from its first frame to the end of Docked; carries of one block by one hand without a
  target in between (a put-down and regrasp) are one subtask; a handover is two, one per hand.

Scenarios: `pick_place`, `pass_by` (brushes past a block without stopping, then places far from it),
`resting_hand` (a hand rests next to a block it never moves), `stacking`, `two_hands` (both hands at once),
`tower_of_three` (two blocks stacked in turn), `handover_place` (one hand sets a block down mid-table, the
other reaches in just after it stops and takes it on), `handover_direct` (hand to hand in mid-air, the giving
hand retreating while the other carries), `slow_place` (a 4 s careful placement), `regrasp` (lift, put back,
let go for 0.7 s, take up again), `push` (the hand pushes a block along the table from its side),
`letter_chain` (three strokes of a letter, each next to the one before; the last comes in past the first and
is set down next to the second). Not in `SCENARIOS` (not part of the example set): `busy_table`, two minutes
of both hands moving ten blocks (for benchmarks).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gfvla_data.config import EngineConfig
from gfvla_data.errors import GfvlaError
from gfvla_data.interactions import COUPLED_MOTION, DOCKED, E_OO, T_OO, FrameLabels
from gfvla_data.tracks import Entity, Tracks, make_tracks

BLOCK_HALF_HEIGHT = 0.025
GRASP_OFFSET = np.array([0.0, 0.0, 0.035])  # hand (palm) above the block centre while holding it
SCENARIOS = (
    "pick_place",
    "pass_by",
    "resting_hand",
    "stacking",
    "two_hands",
    "tower_of_three",
    "handover_place",
    "handover_direct",
    "slow_place",
    "regrasp",
    "push",
    "letter_chain",
)
CROWDED_SCENARIOS = ("crowded_row", "letter_tight", "two_hands_crowded")
"""Crowded tables and two hands at once: blocks 6 cm apart (`crowded_row`), a letter built block against block
(`letter_tight`), both hands moving blocks of one cluster at the same time (`two_hands_crowded`). Not in the
example set: measured beside it (docs/engine.md, "Crowded tables")."""


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling: 0 -> 1 with zero velocity and acceleration at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


@dataclass(frozen=True)
class Reach:
    """The hand moves (alone) to `to` (hand position) in `duration` s."""

    to: tuple[float, float, float]
    duration: float


@dataclass(frozen=True)
class Hold:
    duration: float


@dataclass(frozen=True)
class Carry:
    """The hand carries `block` so that it ends centred at `to`; `via` bends the path (quadratic Bezier
    control point of the block centre) so that it can pass near something without stopping."""

    block: str
    to: tuple[float, float, float]
    duration: float
    place_near: str | None = None
    via: tuple[float, float, float] | None = None
    yaw_change: float = 0.0
    grasp: tuple[float, float, float] = tuple(GRASP_OFFSET)
    """Where the hand is relative to the block centre while it moves it (above it by default; beside it for a push
    or a hand-to-hand pass)."""


@dataclass
class SyntheticDemo:
    name: str
    instruction: str
    tracks: Tracks  # what a perception front-end would give (noise, drops)
    truth_tracks: Tracks  # noiseless, complete
    truth_labels: FrameLabels
    truth_subtasks: list[dict] = field(
        default_factory=list
    )  # start_frame, end_frame (exclusive), hand, object, target
    truth_plan: list[tuple[str, str, str]] = field(default_factory=list)  # (node, side, object)


@dataclass
class _Scene:
    blocks: dict[str, tuple[str, tuple[float, float, float]]]  # name -> (shape label, start centre)
    scripts: dict[str, list]  # hand -> steps
    instruction: str
    hand_rest: dict[str, tuple[float, float, float]] = field(
        default_factory=lambda: {"left_hand": (-0.35, -0.25, 0.15), "right_hand": (0.35, -0.25, 0.15)}
    )
    order: tuple[str, ...] = ("left_hand", "right_hand")  # scripts are integrated in this order: a hand that
    # takes a block from the other one comes after it


def _z(z: float = 0.0) -> float:
    return BLOCK_HALF_HEIGHT + z


def _pick_and_carry(
    block_at,
    block: str,
    to,
    *,
    reach=1.0,
    hold=0.3,
    carry=1.5,
    dock=0.6,
    leave_to=None,
    leave=1.0,
    place_near=None,
    via=None,
    yaw_change=0.0,
    grasp=tuple(GRASP_OFFSET),
) -> list:
    above = tuple(np.add(block_at, grasp))
    steps = [
        Reach(above, reach),
        Hold(hold),
        Carry(block, to, carry, place_near=place_near, via=via, yaw_change=yaw_change, grasp=grasp),
        Hold(dock),
    ]
    if leave_to is not None:
        steps.append(Reach(leave_to, leave))
    return steps


def _scene(name: str, rng: np.random.Generator) -> _Scene:
    def j(s=0.01):
        return float(rng.uniform(-s, s))  # small layout jitter per seed

    if name == "pick_place":
        red, blue = (0.10 + j(), 0.05 + j(), _z()), (-0.10 + j(), 0.15 + j(), _z())
        target = (blue[0] + 0.09, blue[1], _z())
        return _Scene(
            blocks={
                "red_cube": ("cube", red),
                "blue_cuboid": ("cuboid", blue),
                "green_prism": ("prism", (0.30, 0.25, _z())),
            },
            scripts={
                "right_hand": [Hold(0.5)]
                + _pick_and_carry(
                    red,
                    "red_cube",
                    target,
                    place_near="blue_cuboid",
                    leave_to=(0.35, -0.25, 0.15),
                    yaw_change=0.5,
                )
                + [Hold(0.5)],
                "left_hand": [Hold(6.5)],
            },
            instruction="place the red cube next to the blue cuboid",
        )
    if name == "pass_by":
        red, blue = (0.25 + j(), -0.05 + j(), _z()), (0.0 + j(), 0.10 + j(), _z())
        target = (-0.25, 0.10, _z())
        via = (0.0, 0.02, 0.12)  # bends the carry over the blue block, within 0.2 m, without stopping
        return _Scene(
            blocks={"red_cube": ("cube", red), "blue_cuboid": ("cuboid", blue)},
            scripts={
                "right_hand": [Hold(0.5)]
                + _pick_and_carry(red, "red_cube", target, carry=2.0, via=via, leave_to=(0.35, -0.25, 0.15))
                + [Hold(0.5)],
                "left_hand": [Hold(7.0)],
            },
            instruction="move the red cube to the left side",
        )
    if name == "resting_hand":
        red, green = (0.15 + j(), 0.05 + j(), _z()), (-0.20 + j(), 0.05 + j(), _z())
        target = (0.25, 0.20, _z())
        rest_next_to_green = (green[0] + 0.07, green[1] - 0.05, 0.05)
        return _Scene(
            blocks={"red_cube": ("cube", red), "green_prism": ("prism", green)},
            scripts={
                "right_hand": [Hold(0.5)]
                + _pick_and_carry(red, "red_cube", target, leave_to=(0.35, -0.25, 0.15))
                + [Hold(0.5)],
                "left_hand": [Reach(rest_next_to_green, 1.2), Hold(4.0), Reach((-0.35, -0.25, 0.15), 1.0)],
            },
            instruction="move the red cube to the back right",
        )
    if name == "stacking":
        blue, red = (0.0 + j(), 0.10 + j(), _z()), (0.20 + j(), -0.05 + j(), _z())
        on_top = (blue[0], blue[1], _z(2 * BLOCK_HALF_HEIGHT))
        return _Scene(
            blocks={"blue_cube": ("cube", blue), "red_cube": ("cube", red)},
            scripts={
                "right_hand": [Hold(0.5)]
                + _pick_and_carry(
                    red, "red_cube", on_top, carry=1.8, place_near="blue_cube", leave_to=(0.35, -0.25, 0.15)
                )
                + [Hold(0.5)],
                "left_hand": [Hold(6.8)],
            },
            instruction="stack the red cube on the blue cube",
        )
    if name == "two_hands":
        red, blue = (0.22 + j(), 0.0 + j(), _z()), (-0.22 + j(), 0.0 + j(), _z())
        yellow, green = (0.30, 0.30, _z()), (-0.30, 0.30, _z())
        return _Scene(
            blocks={
                "red_cube": ("cube", red),
                "blue_cube": ("cube", blue),
                "yellow_cuboid": ("cuboid", yellow),
                "green_cuboid": ("cuboid", green),
            },
            scripts={
                "right_hand": [Hold(0.5)]
                + _pick_and_carry(
                    red,
                    "red_cube",
                    (yellow[0], yellow[1] - 0.10, _z()),
                    place_near="yellow_cuboid",
                    leave_to=(0.35, -0.25, 0.15),
                )
                + [Hold(0.6)],
                "left_hand": [Hold(0.8)]
                + _pick_and_carry(
                    blue,
                    "blue_cube",
                    (green[0], green[1] - 0.10, _z()),
                    carry=1.7,
                    place_near="green_cuboid",
                    leave_to=(-0.35, -0.25, 0.15),
                )
                + [Hold(0.3)],
            },
            instruction="put the red cube by the yellow block and the blue cube by the green block",
        )
    if name == "tower_of_three":
        base, mid, top = (
            (0.0 + j(), 0.10 + j(), _z()),
            (0.20 + j(), -0.05 + j(), _z()),
            (-0.18 + j(), -0.08 + j(), _z()),
        )
        on_base = (base[0], base[1], _z(2 * BLOCK_HALF_HEIGHT))
        on_mid = (base[0], base[1], _z(4 * BLOCK_HALF_HEIGHT))
        return _Scene(
            blocks={"blue_cube": ("cube", base), "red_cube": ("cube", mid), "green_cube": ("cube", top)},
            scripts={
                "right_hand": [Hold(0.5)]
                + _pick_and_carry(
                    mid, "red_cube", on_base, carry=1.6, place_near="blue_cube", leave_to=(0.30, -0.15, 0.20)
                )
                + _pick_and_carry(
                    top,
                    "green_cube",
                    on_mid,
                    reach=1.2,
                    carry=1.8,
                    place_near="red_cube",
                    via=(base[0] - 0.08, base[1] - 0.05, 0.25),  # over the tower, not past its foot
                    leave_to=(0.35, -0.25, 0.15),
                )
                + [Hold(0.5)],
                "left_hand": [Hold(11.0)],
            },
            instruction="build a tower: red cube on the blue cube, green cube on top",
        )
    if name in ("handover_place", "handover_direct"):
        # The right hand brings the red cube to the middle; the left hand takes it to the green cuboid.
        # "place": the right hand sets it down and leaves, the left hand reaches in just after the block
        # stops; "direct": hand to hand in mid-air, the right hand retreating while the left one carries the block away.
        red, green = (0.25 + j(), 0.0 + j(), _z()), (-0.28 + j(), 0.25 + j(), _z())
        target = (green[0], green[1] - 0.10, _z())
        side = (-0.06, 0.0, 0.0)  # the left hand holds the block from its left side
        if name == "handover_place":
            meet = (0.0 + j(), 0.05 + j(), _z())
            right = [Hold(0.5)] + _pick_and_carry(
                red, "red_cube", meet, dock=0.4, leave_to=(0.35, -0.25, 0.15)
            )
            # the left hand waits within reach, 12 cm off the meeting point, and moves in as the block stops
            left = [Hold(1.5), Reach(tuple(np.add(meet, (-0.12, 0.0, 0.03))), 1.5), Hold(0.3)]
            left += _pick_and_carry(
                meet,
                "red_cube",
                target,
                reach=0.6,
                place_near="green_cuboid",
                grasp=side,
                leave_to=(-0.35, -0.25, 0.15),
            ) + [Hold(0.3)]
            right += [Hold(3.0)]
        else:
            meet = (0.0 + j(), 0.05 + j(), 0.12)
            right = [Hold(0.5)] + _pick_and_carry(
                red, "red_cube", meet, dock=1.2, leave_to=(0.35, -0.25, 0.15)
            )
            right += [Hold(3.1)]
            left = [
                Hold(2.8),
                Reach(tuple(np.add(meet, side)), 1.2),
                Hold(0.5),
                Carry("red_cube", target, 1.5, place_near="green_cuboid", grasp=side),
                Hold(0.6),
                Reach((-0.35, -0.25, 0.15), 1.0),
                Hold(0.3),
            ]
        return _Scene(
            blocks={"red_cube": ("cube", red), "green_cuboid": ("cuboid", green)},
            scripts={"right_hand": right, "left_hand": left},
            instruction="hand the red cube over to the left hand and put it by the green cuboid",
            order=("right_hand", "left_hand"),
        )
    if name == "letter_chain":
        # Three strokes of a letter, each placed next to the one before. The first goes to its spot within
        # d_oo of the third, still waiting at its start; the third comes in past the first (within d_oo of it
        # before the second) and ends next to the second, 10 cm from it and 14 cm from the first.
        first, second = (-0.25 + j(), -0.05 + j(), _z()), (-0.30 + j(), 0.30 + j(), _z())
        third = (0.10 + j(0.005), -0.045 + j(0.005), _z())
        slot1 = (-0.05, 0.08, _z())
        slot2 = (-0.05, 0.18, _z())
        slot3 = (0.05, 0.18, _z())
        rest_l, rest_r = (-0.35, -0.25, 0.15), (0.35, -0.25, 0.15)
        left = [Hold(0.5)] + _pick_and_carry(first, "red_cube", slot1, leave_to=rest_l)
        left += _pick_and_carry(
            second, "red_cuboid", slot2, place_near="red_cube", yaw_change=1.2, leave_to=rest_l
        )
        right = (
            [Hold(9.6)]
            + _pick_and_carry(
                third,
                "blue_cuboid",
                slot3,
                carry=1.8,
                place_near="red_cuboid",
                via=(0.10, 0.02, 0.10),
                yaw_change=-1.2,
                leave_to=rest_r,
            )
            + [Hold(0.5)]
        )
        return _Scene(
            blocks={
                "red_cube": ("cube", first),
                "red_cuboid": ("cuboid", second),
                "blue_cuboid": ("cuboid", third),
            },
            scripts={"left_hand": left + [Hold(5.5)], "right_hand": right},
            instruction="build the letter with the blocks, each next to the one before",
        )
    if name == "slow_place":
        red, blue = (0.16 + j(), 0.04 + j(), _z()), (-0.05 + j(), 0.10 + j(), _z())
        target = (blue[0] + 0.09, blue[1], _z())
        return _Scene(
            blocks={"red_cube": ("cube", red), "blue_cuboid": ("cuboid", blue)},
            scripts={
                "right_hand": [Hold(0.5)]
                + _pick_and_carry(
                    red, "red_cube", target, carry=4.0, place_near="blue_cuboid", leave_to=(0.35, -0.25, 0.15)
                )
                + [Hold(0.5)],
                "left_hand": [Hold(8.9)],
            },
            instruction="slowly place the red cube next to the blue cuboid",
        )
    if name == "regrasp":
        red, blue = (0.15 + j(), 0.0 + j(), _z()), (-0.10 + j(), 0.12 + j(), _z())
        lifted = (red[0], red[1], _z(0.04))
        above = tuple(np.add(red, GRASP_OFFSET))
        return _Scene(
            blocks={"red_cube": ("cube", red), "blue_cuboid": ("cuboid", blue)},
            scripts={
                "right_hand": [
                    Hold(0.5),
                    Reach(above, 1.0),
                    Hold(0.3),
                    Carry("red_cube", lifted, 0.5),
                    Carry("red_cube", red, 0.6),
                    Hold(0.7),
                    Carry("red_cube", (blue[0] + 0.09, blue[1], _z()), 1.5, place_near="blue_cuboid"),
                    Hold(0.6),
                    Reach((0.35, -0.25, 0.15), 1.0),
                    Hold(0.5),
                ],
                "left_hand": [Hold(6.7)],
            },
            instruction="put the red cube next to the blue cuboid",
        )
    if name == "push":
        red, blue = (0.20 + j(), -0.05 + j(), _z()), (-0.10 + j(), 0.05 + j(), _z())
        behind = (0.06, 0.0, 0.0)  # the hand pushes from the block's +x side, along the table
        return _Scene(
            blocks={"red_cube": ("cube", red), "blue_cuboid": ("cuboid", blue)},
            scripts={
                "right_hand": [Hold(0.5)]
                + _pick_and_carry(
                    red,
                    "red_cube",
                    (0.02, red[1], _z()),
                    place_near="blue_cuboid",
                    grasp=behind,
                    leave_to=(0.35, -0.25, 0.15),
                )
                + [Hold(0.5)],
                "left_hand": [Hold(5.9)],
            },
            instruction="push the red cube towards the blue cuboid",
        )
    if name == "crowded_row":
        # Five cubes in a row 6 cm apart; the right hand takes the middle one out and sets it 6 cm in front of
        # the row's right end, the left hand then takes the left end one and sets it against the first.
        row = [(-0.12 + 0.06 * i + j(0.003), 0.15 + j(0.003), _z()) for i in range(5)]
        names = [f"cube_{i}" for i in range(5)]
        first_to = (row[4][0], row[4][1] - 0.06, _z())
        second_to = (first_to[0] - 0.06, first_to[1], _z())
        return _Scene(
            blocks={n: ("cube", p) for n, p in zip(names, row)},
            scripts={
                "right_hand": [Hold(0.5)]
                + _pick_and_carry(
                    row[2], "cube_2", first_to, place_near="cube_4", leave_to=(0.35, -0.25, 0.15)
                )
                + [Hold(3.6)],
                "left_hand": [Hold(3.6)]
                + _pick_and_carry(
                    row[0], "cube_0", second_to, place_near="cube_2", leave_to=(-0.35, -0.25, 0.15)
                )
                + [Hold(0.5)],
            },
            instruction="take the middle cube out of the row and put the first one next to it",
        )
    if name == "letter_tight":
        # A letter L of four cubes, each set against the one before (6 cm centre to centre, 1 cm gap), by one
        # hand, from a start row 6 cm apart.
        start = [(0.10 + 0.06 * i + j(0.003), -0.05 + j(0.003), _z()) for i in range(4)]
        names = [f"cube_{i}" for i in range(4)]
        slots = [(-0.15, 0.25, _z()), (-0.15, 0.19, _z()), (-0.15, 0.13, _z()), (-0.09, 0.13, _z())]
        steps: list = [Hold(0.5)]
        for i in range(4):
            steps += _pick_and_carry(
                start[i],
                names[i],
                slots[i],
                place_near=names[i - 1] if i else None,
                dock=0.5,
                leave_to=(0.30, -0.20, 0.15),
            )
        return _Scene(
            blocks={n: ("cube", p) for n, p in zip(names, start)},
            scripts={
                "right_hand": steps + [Hold(0.5)],
                "left_hand": [Hold(sum(x.duration for x in steps) + 0.5)],
            },
            instruction="build the letter L, each cube against the one before",
        )
    if name == "two_hands_crowded":
        # Both hands at once, on blocks 6 cm apart: each takes a block from the same cluster and sets it beside
        # its own target block, starting and stopping together.
        cluster = [(-0.06 + 0.06 * i + j(0.003), 0.05 + j(0.003), _z()) for i in range(3)]
        left_t, right_t = (-0.30, 0.28, _z()), (0.30, 0.28, _z())
        blocks = {
            "cube_l": ("cube", cluster[0]),
            "cube_m": ("cube", cluster[1]),
            "cube_r": ("cube", cluster[2]),
        }
        blocks.update({"target_l": ("cuboid", left_t), "target_r": ("cuboid", right_t)})
        return _Scene(
            blocks=blocks,
            scripts={
                "left_hand": [Hold(0.5)]
                + _pick_and_carry(
                    cluster[0],
                    "cube_l",
                    (left_t[0] + 0.07, left_t[1], _z()),
                    place_near="target_l",
                    leave_to=(-0.35, -0.25, 0.15),
                )
                + [Hold(0.5)],
                "right_hand": [Hold(0.5)]
                + _pick_and_carry(
                    cluster[2],
                    "cube_r",
                    (right_t[0] - 0.07, right_t[1], _z()),
                    place_near="target_r",
                    leave_to=(0.35, -0.25, 0.15),
                )
                + [Hold(0.5)],
            },
            instruction="with both hands at once, put the outer cubes by the blocks behind them",
        )
    if name == "busy_table":
        # Ten blocks in two rows; for two minutes each hand keeps moving its own five between their spot and a
        # free spot in front, next to a neighbour (for benchmarks: many interactions on a full table).
        blocks, scripts = {}, {}
        for side, hand, x0 in (("left", "left_hand", -0.32), ("right", "right_hand", 0.08)):
            names = [f"{side}_block_{i}" for i in range(5)]
            home = {n: (x0 + 0.06 * i + j(0.005), 0.20 + j(0.005), _z()) for i, n in enumerate(names)}
            blocks.update({n: ("cube", home[n]) for n in names})
            steps, at, t = [Hold(0.3 if side == "left" else 1.0)], dict(home), 0.0
            k = 0
            while t < 115.0:
                n = names[k % 5]
                to = home[n] if at[n] != home[n] else (home[n][0], home[n][1] - 0.12, _z())
                near = min(
                    (o for o in names if o != n), key=lambda o: float(np.linalg.norm(np.subtract(at[o], to)))
                )
                moves = _pick_and_carry(
                    at[n], n, to, carry=1.2, dock=0.5, leave_to=(x0 + 0.12, -0.05, 0.15), place_near=near
                )
                steps += moves
                t += sum(m.duration for m in moves)
                at[n], k = to, k + 1
            scripts[hand] = steps
        return _Scene(blocks=blocks, scripts=scripts, instruction="move the blocks back and forth")
    raise GfvlaError(
        f"unknown synthetic scenario {name!r}; choose one of {list(SCENARIOS + CROWDED_SCENARIOS)}"
    )


def make_demo(
    scenario: str = "pick_place",
    seed: int = 0,
    fps: float = 30.0,
    noise_m: float = 0.0,
    drop_rate: float = 0.0,
    config: EngineConfig | None = None,
) -> SyntheticDemo:
    """Generate one demo: noiseless truth, its labels, and tracks with `noise_m` Gaussian position noise (per
    axis) and a `drop_rate` fraction of randomly masked entity-frames."""
    cfg = config or EngineConfig()
    rng = np.random.default_rng(seed)
    scene = _scene(scenario, rng)
    hands = list(scene.hand_rest)
    blocks = list(scene.blocks)
    entities = [Entity(h, "hand", "hand") for h in hands] + [
        Entity(b, "object", scene.blocks[b][0]) for b in blocks
    ]
    duration = max(sum(s.duration for s in steps) for steps in scene.scripts.values())
    t_count = int(round(duration * fps)) + 1
    ts = np.arange(t_count) / fps
    e_index = {e.name: i for i, e in enumerate(entities)}
    pos = np.zeros((t_count, len(entities), 3))
    yaw = np.zeros((t_count, len(entities)))
    for b in blocks:
        pos[:, e_index[b]] = scene.blocks[b][1]
    carries: dict[str, list[tuple[int, int, Carry]]] = {h: [] for h in hands}

    # Integrate each hand's script; a carry moves its block with the hand (blocks keep their last pose after).
    for h in sorted(hands, key=scene.order.index):
        hi = e_index[h]
        cur = np.array(scene.hand_rest[h], dtype=float)
        t0 = 0.0
        steps = scene.scripts.get(h, [])
        for step in steps:
            f0, f1 = int(round(t0 * fps)), int(round((t0 + step.duration) * fps))
            s = min_jerk((ts[f0 : f1 + 1] - t0) / step.duration)[:, None] if f1 > f0 else np.ones((1, 1))
            if isinstance(step, Reach):
                end = np.array(step.to, dtype=float)
                pos[f0 : f1 + 1, hi] = cur + (end - cur) * s
                cur = end
            elif isinstance(step, Hold):
                pos[f0 : f1 + 1, hi] = cur
            elif isinstance(step, Carry):
                bi = e_index[step.block]
                b0 = pos[f0, bi].copy()
                b1 = np.array(step.to, dtype=float)
                if step.via is None:
                    path = b0 + (b1 - b0) * s
                else:
                    c = np.array(step.via, dtype=float)
                    path = (1 - s) ** 2 * b0 + 2 * (1 - s) * s * c + s**2 * b1
                pos[f0 : f1 + 1, bi] = path
                pos[f1 + 1 :, bi] = b1
                y0 = yaw[f0, bi]
                yaw[f0 : f1 + 1, bi] = y0 + step.yaw_change * s[:, 0]
                yaw[f1 + 1 :, bi] = y0 + step.yaw_change
                grasp = np.array(step.grasp, dtype=float)
                pos[f0 : f1 + 1, hi] = path + grasp
                cur = b1 + grasp
                carries[h].append((f0, f1, step))
            t0 += step.duration
        f_end = int(round(t0 * fps))
        pos[f_end:, hi] = cur

    orient = np.zeros_like(pos)
    orient[:, :, 2] = yaw
    truth = make_tracks(entities, pos, fps, orientation=orient, source=f"synthetic:{scenario}:{seed}")
    labels, subtasks, plan = _truth_labels(truth, carries, hands, blocks, e_index, cfg)

    noisy_pos = pos + rng.normal(0.0, noise_m, pos.shape) if noise_m > 0 else pos
    valid = rng.random((t_count, len(entities))) >= drop_rate if drop_rate > 0 else None
    observed = make_tracks(
        entities,
        noisy_pos,
        fps,
        orientation=orient,
        valid=valid,
        source=f"synthetic:{scenario}:{seed}:noise={noise_m}:drop={drop_rate}",
    )
    return SyntheticDemo(
        name=scenario,
        instruction=scene.instruction,
        tracks=observed,
        truth_tracks=truth,
        truth_labels=labels,
        truth_subtasks=subtasks,
        truth_plan=plan,
    )


def _truth_labels(truth: Tracks, carries, hands, blocks, e_index, cfg: EngineConfig):
    t_count = truth.num_frames
    pos = truth.position
    objects = truth.objects
    slot = {truth.entities[o].name: k for k, o in enumerate(objects)}
    h_count = len(hands)
    ho_rel = np.zeros((t_count, h_count), dtype=np.int8)
    ho_obj = np.full((t_count, h_count), -1, dtype=np.int16)
    oo_rel = np.zeros((t_count, h_count), dtype=np.int8)
    oo_obj = np.full((t_count, h_count), -1, dtype=np.int16)
    subtasks = []
    for k, h in enumerate(hands):
        hi = e_index[h]
        for n, (f0, f1, step) in enumerate(carries[h]):
            bi = e_index[step.block]
            m = slot[step.block]
            ho_rel[f0 : f1 + 1, k] = COUPLED_MOTION
            ho_obj[f0 : f1 + 1, k] = m
            # Docked until the hand leaves reach (instantaneous distance), takes the block up again, or the
            # other hand starts moving the block (a handover).
            nxt = [c[0] for c in carries[h][n + 1 : n + 2]]
            nxt += [
                g0
                for other in hands
                if other != h
                for g0, _, st in carries[other]
                if st.block == step.block and g0 > f1
            ]
            stop = min(nxt, default=t_count)
            f = f1 + 1
            while f < stop and np.linalg.norm(pos[f, hi] - pos[f, bi]) <= cfg.ho_distance_m:
                ho_rel[f, k] = DOCKED
                ho_obj[f, k] = m
                f += 1
            end = f
            # OO within this HO span [f0, end).
            span = np.arange(f0, end)
            others = [b for b in blocks if b != step.block]
            if others:
                d = np.stack(
                    [np.linalg.norm(pos[span, e_index[b]] - pos[span, bi], axis=1) for b in others], axis=1
                )
                near = d.min(axis=1) <= cfg.oo_distance_m
                nearest = np.argmin(d, axis=1)
                for i, f in enumerate(span):
                    if near[i]:
                        oo_rel[f, k] = T_OO
                        oo_obj[f, k] = slot[others[nearest[i]]]
                if step.place_near is not None:
                    j = others.index(step.place_near)
                    inside = d[:, j] <= cfg.oo_distance_m
                    # The final approach: from the last entry into d_oo of the target until the HO ends.
                    outside = np.flatnonzero(~inside)
                    first = outside[-1] + 1 if len(outside) else 0
                    oo_rel[span[first:], k] = E_OO
                    oo_obj[span[first:], k] = slot[step.place_near]
            subtasks.append(
                {
                    "start_frame": int(f0),
                    "end_frame": int(end),
                    "hand": h,
                    "object": step.block,
                    "target": step.place_near,
                }
            )
    # A block put down without a target and taken up again by the same hand stays one subtask (a regrasp).
    merged: list[dict] = []
    for sub in sorted(subtasks, key=lambda s: (s["hand"], s["start_frame"])):
        prev = merged[-1] if merged else None
        if (
            prev
            and prev["hand"] == sub["hand"]
            and prev["object"] == sub["object"]
            and prev["target"] is None
        ):
            prev["end_frame"], prev["target"] = sub["end_frame"], sub["target"]
        else:
            merged.append(sub)
    subtasks = sorted(merged, key=lambda s: (s["start_frame"], s["hand"]))
    from gfvla_data.plan import (
        step_keys_for,  # the planner's grouping of simultaneous subtasks into dual steps
    )
    from gfvla_data.segmentation import Subtask

    plan = step_keys_for(
        [Subtask(s["start_frame"], s["end_frame"], s["hand"], s["object"], s["target"]) for s in subtasks]
    )
    labels = FrameLabels(
        hands=list(truth.hands),
        objects=list(objects),
        ho_relation=ho_rel,
        ho_object=ho_obj,
        oo_relation=oo_rel,
        oo_object=oo_obj,
    )
    return labels, subtasks, plan
