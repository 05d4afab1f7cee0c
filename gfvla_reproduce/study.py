"""What a reproduction run covers: tasks, demos per task, new layouts, perception, ablations (`quick` and `full`)."""

from __future__ import annotations

from dataclasses import dataclass, replace

from gfvla_data.errors import GfvlaError

# Experiment III: grasp / place over shape generalization, spatial relation, absolute and relative pose.
EXP3_TASKS = ("shape_cube", "shape_cuboid", "shape_prism", "spatial_next_to", "pose_6d", "relative_above")
# Experiment IV: long-horizon assemblies, one human demo each.
EXP4_TASKS = (
    "letter_R",
    "letter_V",
    "letter_L",
    "letter_M",
    "letters_VLM",
    "tower_square",
    "tower_asymmetric",
    "tower_triangular_base",
)
PERCEPTION = (
    "exact",
    "aruco",
)  # exact: the recorded tracks given to the `tracks` back-end; aruco: markers in video

# The paper's figures (arXiv 2508.05342: abstract and Exp IV; real dual-arm hardware, human RGB-D videos).
PAPER = {"gra": "> 0.95", "tsa": "0.93", "gsr": "0.94", "psr": "0.89", "tsr": "0.90", "tsr_exp4": "0.88-0.92"}


@dataclass(frozen=True)
class Study:
    name: str
    tasks: tuple[str, ...]
    demos_per_task: int  # Exp I / II score all of them; Exp III / IV execute the first demo's plan
    new_layouts: int  # seeds the first demo's plan is executed in besides its own layout
    ablation_layouts: int = 1  # the first of those seeds the ablations run in
    perception: str = "exact"
    ablations: bool = True  # no verify, no graph, absolute placements only (executions in new layouts)
    literal_engine: bool = False  # convert once more with recipes/engine_paper_literal.yaml
    width: int = 160  # demo video size: exact perception needs no pixels; ArUco needs 640 x 480
    height: int = 120
    demo_seed0: int = 100  # demo seeds: demo_seed0 + 10 * task index + k
    layout_seed0: int = 1000  # new layouts: layout_seed0 + j

    @property
    def exp3(self) -> tuple[str, ...]:
        return tuple(t for t in self.tasks if t in EXP3_TASKS)

    @property
    def exp4(self) -> tuple[str, ...]:
        return tuple(t for t in self.tasks if t in EXP4_TASKS)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


QUICK = Study("quick", EXP3_TASKS + EXP4_TASKS, demos_per_task=1, new_layouts=3, ablation_layouts=1)
FULL = Study(
    "full", EXP3_TASKS + EXP4_TASKS, demos_per_task=3, new_layouts=10, ablation_layouts=3, literal_engine=True
)


def make_study(
    quick: bool,
    perception: str = "exact",
    new_layouts: int | None = None,
    tasks: list[str] | None = None,
    demos_per_task: int | None = None,
) -> Study:
    from lerobot_env_gfvla.tasks import parse_task

    s = QUICK if quick else FULL
    if perception not in PERCEPTION:
        raise GfvlaError(f"--perception {perception}: use one of {list(PERCEPTION)}")
    if perception == "aruco":
        s = replace(s, perception="aruco", width=640, height=480)
    if new_layouts is not None:
        if new_layouts < 0:
            raise GfvlaError(f"--new-layouts {new_layouts}: must be 0 or more")
        s = replace(s, new_layouts=new_layouts, ablation_layouts=min(s.ablation_layouts, new_layouts))
    if demos_per_task is not None:
        if demos_per_task < 1:
            raise GfvlaError(f"--demos-per-task {demos_per_task}: need at least 1")
        s = replace(s, demos_per_task=demos_per_task)
    if tasks:
        for t in tasks:
            parse_task(t)
            if t not in EXP3_TASKS + EXP4_TASKS:
                raise GfvlaError(
                    f"--tasks {t}: not in the paper's experiments; choose from "
                    f"{list(EXP3_TASKS + EXP4_TASKS)}"
                )
        s = replace(s, tasks=tuple(tasks))
    return s
