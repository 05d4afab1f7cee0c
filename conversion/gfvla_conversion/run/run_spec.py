"""What a conversion run is: the user's options, and the run spec every worker reads (`<out>.partial/run.json`).

The run spec fixes the sources (index, path, key), their cut into chunks, the dataset spec (roster, fps,
cameras), the engine config and the reader's options; `--resume` refuses a run whose spec differs (`identity`)
and keeps the original chunks.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from gfvla_conversion.common import atomic_json
from gfvla_conversion.common import schema as S
from gfvla_conversion.readers.stamps import DEFAULT_STAMP_TOLERANCE_S
from gfvla_conversion.readers.timebase import RunTimeBase
from gfvla_conversion.write.encoding import EncodingOptions
from gfvla_data.errors import GfvlaError

RUN_FORMAT = "gfvla.convert_run/3"  # /2: chunks of many sources; /3: typed reader options and time base
DEFAULT_CHUNK_EPISODES = 100
KINDS = ("demos", "trials")
ON_ERROR = ("skip", "fail")


@dataclass
class ConvertOptions:
    kind: str  # "demos" | "trials"
    sources: list[Path]
    out: Path
    repo_id: str | None = None
    on_error: str = "skip"
    resume: bool = False
    backend: str = "aruco"  # demos
    backend_options: dict = field(default_factory=dict)  # demos: {backend name: {option: value}}
    topic_map: Path | None = None  # trials
    stamp_tolerance_s: float = DEFAULT_STAMP_TOLERANCE_S  # trials: how far header stamps may step back
    fps: float | None = None  # --fps: the dataset's fps (`RunTimeBase` works out the default once)
    config: Path | None = None  # engine config file
    entities: Path | None = None  # roster file
    vcodec: str = S.DEFAULT_VCODEC
    robot_type: str | None = None
    workers: int = 1
    encoder_threads: int | None = None
    encoding: EncodingOptions = field(default_factory=EncodingOptions)  # streaming, depth preset
    chunk_episodes: int = DEFAULT_CHUNK_EPISODES  # sources per chunk dataset, at most
    tasks: int | None = None  # slurm array tasks (the chunk layout's parallelism instead of `workers`)
    report: Path | None = None  # default <out>.report.json
    progress: bool = True

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        self.sources = [Path(s) for s in self.sources]
        if self.kind not in KINDS:
            raise GfvlaError(f"convert: unknown source kind {self.kind!r}; use one of {KINDS}")
        if self.on_error not in ON_ERROR:
            raise GfvlaError(f"--on-error {self.on_error}: use 'skip' or 'fail'")
        if self.workers < 1:
            raise GfvlaError(f"--workers {self.workers}: must be at least 1")
        if self.chunk_episodes < 1:
            raise GfvlaError(f"--chunk-episodes {self.chunk_episodes}: must be at least 1")
        if self.tasks is not None and self.tasks < 1:
            raise GfvlaError(f"--tasks {self.tasks}: must be at least 1")
        if not self.stamp_tolerance_s >= 0:  # NaN too
            raise GfvlaError(
                f"--stamp-tolerance {self.stamp_tolerance_s}: must be 0 or more seconds "
                f"(default {DEFAULT_STAMP_TOLERANCE_S:g}; 0 refuses any stamp out of order)"
            )
        if self.kind == "trials" and self.topic_map is None:
            raise GfvlaError(
                "convert trials: no topic map; pass --map recipes/<robot>.yaml "
                "(recipes/gfvla_sim_trials.yaml for the simulated world)"
            )

    @property
    def partial(self) -> Path:
        return self.out.with_name(self.out.name + ".partial")

    @property
    def report_path(self) -> Path:
        return Path(self.report) if self.report else self.out.with_name(self.out.name + ".report.json")


@dataclass
class PlannedSource:
    index: int
    path: str
    key: str  # sha256 of (resolved path, size, mtime)

    @property
    def name(self) -> str:
        return f"{self.index:06d}-{self.key[:16]}"


@dataclass(frozen=True)
class ReaderOptions:
    """How every source of a run is read, besides its time base: trials, the topic map and the stamp tolerance;
    demos, the perception back-end and its options."""

    topic_map: str | None = None  # trials: the resolved path of the topic map
    # trials: how far (s) a header stamp may lie behind an earlier-logged one and be put in stamp order
    stamp_tolerance_s: float | None = None
    backend: str | None = None  # demos: the perception back-end (`a+b` joins several)
    backend_options: dict = field(default_factory=dict)  # demos: {back-end name: {option: value}}


@dataclass
class RunSpec:
    """Everything a worker needs to convert any source of the run, stored as `<out>.partial/run.json`."""

    kind: str
    out: str
    repo_id: str
    on_error: str
    sources: list[PlannedSource]
    spec: dict  # DatasetSpec as JSON
    engine_config: dict
    reader: ReaderOptions
    time_base: RunTimeBase  # the dataset's fps against the sources' (worked out once, before the pre-scan)
    chunks: list[list[int]] = field(
        default_factory=list
    )  # source indices of each chunk, contiguous, in order
    encoder_threads: int | None = None
    encoding: dict = field(default_factory=dict)  # EncodingOptions.to_dict(): how, not what, is written
    probe_skips: list[dict] = field(
        default_factory=list
    )  # sources refused while planning (with --on-error skip)
    format: str = RUN_FORMAT

    # --- paths ---
    @property
    def partial(self) -> Path:
        o = Path(self.out)
        return o.with_name(o.name + ".partial")

    @property
    def chunks_dir(self) -> Path:
        return self.partial / "chunks"

    @property
    def final(self) -> Path:
        return self.partial / "final"

    def chunk_dir(self, c: int) -> Path:
        """The complete chunk dataset (the writer builds it in `<this>.partial`)."""
        return self.chunks_dir / f"c{c:05d}"

    def manifest_file(self, c: int) -> Path:
        return self.chunks_dir / f"c{c:05d}.json"

    def progress_file(self, c: int) -> Path:
        return self.chunks_dir / f"c{c:05d}.progress.json"

    def probe_skipped(self) -> set[int]:
        return {d["index"] for d in self.probe_skips}

    # --- (de)serialisation ---
    def identity(self) -> dict:
        """What must be equal for --resume to continue a run (the chunk layout stays the original run's)."""
        d = self.to_dict()
        for k in ("on_error", "encoder_threads", "encoding", "probe_skips", "chunks"):
            d.pop(k, None)
        return d

    def to_dict(self) -> dict:
        d = asdict(self)
        d["sources"] = [asdict(s) for s in self.sources]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> RunSpec:
        d = dict(d)
        d["sources"] = [PlannedSource(**s) for s in d["sources"]]
        d["reader"] = ReaderOptions(**d["reader"])
        d["time_base"] = RunTimeBase.from_dict(d["time_base"])
        return cls(**d)

    def save(self) -> None:
        atomic_json.atomic_write_json(self.partial / "run.json", self.to_dict())

    @classmethod
    def load(cls, partial: str | Path) -> RunSpec:
        path = Path(partial) / "run.json"
        try:
            d = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise GfvlaError(
                f"{path}: cannot be read ({exc}); remove {Path(partial)} and convert again"
            ) from None
        if d.get("format") != RUN_FORMAT:
            raise GfvlaError(f"{path}: not a {RUN_FORMAT} run spec; remove {Path(partial)} and convert again")
        return cls.from_dict(d)

    def dataset_spec(self) -> S.DatasetSpec:
        return spec_from_dict(self.spec)

    def engine(self):
        from gfvla_data.config import EngineConfig

        return EngineConfig.from_dict(self.engine_config, source=f"{self.partial / 'run.json'}")


def spec_to_dict(spec: S.DatasetSpec) -> dict:
    return {
        "roster": spec.roster.to_dict(),
        "fps": spec.fps,
        "cameras": [asdict(c) for c in spec.cameras],
        "planar": spec.planar,
        "robot_type": spec.robot_type,
        "use_videos": spec.use_videos,
        "vcodec": spec.vcodec,
    }


def spec_from_dict(d: dict) -> S.DatasetSpec:
    return S.DatasetSpec(
        roster=S.Roster.from_dict(d["roster"]),
        fps=d["fps"],
        cameras=tuple(S.CameraSpec(**c) for c in d["cameras"]),
        planar=d["planar"],
        robot_type=d["robot_type"],
        use_videos=d["use_videos"],
        vcodec=d["vcodec"],
    )


def chunk_layout(indices: list[int], chunk_episodes: int, parallel: int) -> list[list[int]]:
    """Cut `indices` (in order) into contiguous chunks of at most `chunk_episodes`, as a multiple of
    `parallel` chunks (every rank the same share) but never more chunks than sources; sizes differ by at most one."""
    n = len(indices)
    if n == 0:
        return []
    per_rank = -(-n // (chunk_episodes * parallel))  # chunks per rank so that none exceeds chunk_episodes
    count = min(n, per_rank * parallel)
    base, extra = divmod(n, count)
    out, at = [], 0
    for c in range(count):
        size = base + (c < extra)
        out.append(indices[at : at + size])
        at += size
    return out
