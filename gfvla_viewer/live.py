"""Live rerun recordings of episodes while they run: one recording per episode, each sample's scene graph (the 3D
world and the graph view, drawn as `gfvla view` draws a converted episode), the commands, the grasp / place
events and the generated plan, logged as they happen.

`LiveRecordings` is where they go: `spawn` (a rerun viewer on this machine), `serve` (a gRPC server and a web
viewer; it keeps serving after the run until Ctrl-C), or a `.rrd` path (every episode into one file, written
under a temporary name and renamed when the run ends). `RerunLiveSink` is the sink of
`lerobot_env_gfvla.live_graph.LiveGraphWatcher` (it knows nothing of the env: it takes names, graphs, numbers).
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from gfvla_data.errors import GfvlaError
from gfvla_data.scene_graph import SceneGraph
from gfvla_viewer.blueprint import scene_views
from gfvla_viewer.columns import entity_colors_of, graph_series, world_series
from gfvla_viewer.log_episode import world_eye
from gfvla_viewer.output import check_output, spawn_viewer, write_parts

TARGETS = ("spawn", "serve")  # or a path ending in .rrd
ONE_ROW = np.zeros(1, dtype=np.int64)
ARMS = ("left", "right")  # the 14-D action: left arm first, then right
ARM_ACTION_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")


def check_target(target: str) -> None:
    """One line for a target that is neither `spawn`, `serve` nor a writable new .rrd path."""
    if target in TARGETS:
        return
    check_output(Path(target), force=False)


class LiveRecordings:
    """Recordings made while a run goes on, sent where `target` says (see the module docstring)."""

    def __init__(self, target: str, application_id: str, web_port: int | None = None):
        check_target(target)
        self.target = target
        self.application_id = application_id
        self.web_port = web_port
        self._recordings: list[rr.RecordingStream] = []
        self._parts: list[Path] = []
        self._scratch: Path | None = None
        self._url: str | None = None
        if target not in TARGETS:
            path = Path(target)
            self._scratch = Path(tempfile.mkdtemp(prefix=".gfvla-live-", dir=path.parent))

    def new(self, recording_id: str, name: str) -> rr.RecordingStream:
        rec = rr.RecordingStream(application_id=self.application_id, recording_id=recording_id)
        if self.target == "spawn":
            spawn_viewer(rec, "--view FILE.rrd")
        elif self.target == "serve":
            if self._url is None:
                self._url = rec.serve_grpc()
                rr.serve_web_viewer(web_port=self.web_port, open_browser=False, connect_to=self._url)
                print(
                    f"live view: recordings at {self._url}, web viewer on port {self.web_port or 9090}",
                    file=sys.stderr,
                )
            else:
                rec.connect_grpc(self._url)
        else:
            part = self._scratch / f"{len(self._parts):05d}.rrd"
            rec.save(part)
            self._parts.append(part)
        rec.send_recording_name(name)
        self._recordings.append(rec)
        return rec

    def close(self) -> Path | None:
        """Flush every recording; a file target is written (and returned); `serve` keeps serving until Ctrl-C."""
        for rec in self._recordings:
            rec.flush()
        if self._scratch is not None:
            for rec in self._recordings:
                rec.disconnect()  # closes the file sink: writes the footer
            path = Path(self.target)
            try:
                if not self._parts:
                    raise GfvlaError(f"{path}: no episode ran, so there is nothing to write")
                return write_parts(self._parts, path, "write fewer episodes per file (--episodes)")
            finally:
                shutil.rmtree(self._scratch, ignore_errors=True)
        if self.target == "serve" and self._url is not None:
            print(f"live view: the run has ended; still serving {self._url}; Ctrl-C stops", file=sys.stderr)
            while True:
                time.sleep(1.0)
        return None

    def abort(self) -> None:
        """The run failed: nothing half-written is left behind."""
        for rec in self._recordings:
            rec.disconnect()
        if self._scratch is not None:
            shutil.rmtree(self._scratch, ignore_errors=True)


def live_blueprint(eye: rrb.EyeControls3D | None, following: bool) -> rrb.Blueprint:
    """The 3D world and the commands beside the graph and the texts; `following`: the time cursor stays on the
    latest sample (a live stream), else it waits at the start (a file)."""
    graph, world = scene_views({"graph", "world/objects"}, eye)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                world,
                *(
                    rrb.TimeSeriesView(
                        origin=f"action/{arm}",
                        name=f"{arm} arm command (x y z roll pitch yaw gripper)",
                        plot_legend=rrb.PlotLegend(visible=False),  # seven names would cover the curves
                    )
                    for arm in ARMS
                ),
                row_shares=[2.0, 1.0, 1.0],
            ),
            rrb.Vertical(
                graph,
                rrb.Tabs(
                    rrb.TextLogView(origin="events", name="grasps and places"),
                    rrb.TextDocumentView(origin="plan", name="generated plan"),
                    rrb.TextDocumentView(origin="episode", name="episode"),
                ),
                row_shares=[1.4, 1.0],
            ),
            column_shares=[1.3, 1.0],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(
            state="collapsed", timeline="sim_time", play_state="following" if following else "paused"
        ),
    )


class RerunLiveSink:
    """A `LiveSink` that logs each episode into its own recording of `recordings`."""

    def __init__(self, recordings: LiveRecordings, run_name: str):
        self.recordings = recordings
        self.run_name = run_name
        self.rec: rr.RecordingStream | None = None
        self._colors: dict[str, tuple[int, int, int]] = {}
        self._statics_sent = False
        self._header = ""

    def begin(self, episode) -> None:
        name = f"{self.run_name} {episode.task} seed {episode.seed}"
        self.rec = self.recordings.new(
            f"{self.run_name}_{episode.task}_seed_{episode.seed}".replace(" ", "_"), name
        )
        self._colors = entity_colors_of(episode.hands, episode.objects)
        self._statics_sent = False
        self._header = (
            f"**{episode.task}**, seed {episode.seed}: {episode.instruction}\n\nscene graph: "
            f"{episode.graph_source}"
        )
        self.rec.log("episode", rr.TextDocument(self._header, media_type="text/markdown"), static=True)
        for arm in ARMS:
            for part in ARM_ACTION_NAMES:
                self.rec.log(
                    f"action/{arm}/{part}",
                    rr.SeriesLines(names=[f"{arm} {part}"], widths=[1.5]),
                    static=True,
                )

    def graph(self, sample: int, t: float, graph: SceneGraph) -> None:
        rec = self.rec
        rec.set_time("sample", sequence=sample)
        rec.set_time("sim_time", duration=t)
        series = world_series([graph], self._colors, ONE_ROW) + graph_series([graph], self._colors, ONE_ROW)
        if not self._statics_sent:  # the first sample: the layout, its 3D view framing the table as it starts
            following = self.recordings.target in TARGETS
            rec.send_blueprint(live_blueprint(world_eye(series), following))
        for s in series:
            if not self._statics_sent:
                for st in s.static:
                    rec.log(s.path, st, static=True)
            rec.log(s.path, s.row(0))
        self._statics_sent = True

    def step(self, step: int, t: float, action: np.ndarray, events: Sequence[dict], success: bool) -> None:
        rec = self.rec
        rec.set_time("sim_time", duration=t)
        rec.set_time("env_step", sequence=step)
        for arm_index, arm in enumerate(ARMS):
            for k, part in enumerate(ARM_ACTION_NAMES):
                rec.log(f"action/{arm}/{part}", rr.Scalars(float(action[7 * arm_index + k])))
        for e in events:
            rec.log("events", rr.TextLog(event_text(e), level="INFO" if e.get("success") else "WARN"))

    def plan(self, text: str) -> None:
        self.rec.log("plan", rr.TextDocument(text))

    def end(self, summary: dict) -> None:
        if self.rec is None:
            return
        result = "success" if summary.get("success") else "failure"
        text = f"{self._header}\n\n**{result}** after {summary.get('steps', 0)} env steps"
        self.rec.log("episode", rr.TextDocument(text, media_type="text/markdown"), static=True)
        self.rec.flush()


def event_text(event: dict) -> str:
    """One line per grasp / place event of the env's success tracker."""
    what = " ".join(str(event.get(k)) for k in ("arm", "kind", "object") if event.get(k) is not None)
    return f"{what}: {'ok' if event.get('success') else 'failed'}"
