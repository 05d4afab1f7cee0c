"""`gfvla view DATASET` (episodes in rerun) and `gfvla plot DATASET` (the paper-style figure from a dataset)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from gfvla_data.errors import GfvlaError

VIEW_HELP = """\
Show episodes of a LeRobot v3 dataset in rerun: cameras (video, depth), the 3D world with hands and blocks, the
scene graph, entropy / mutual-information / distance curves, the segmentation lanes, the plan with the current
subtask, state, action and language rows. Works on any LeRobot v3 dataset; without gfvla columns it shows
cameras, state, action and language. Each episode is one recording (timelines frame_index and timestamp).

Output (one of):
  --save FILE.rrd   write a file; open it with `rerun FILE.rrd`. Several episodes go into one file, one
                    recording each (the viewer's recording list selects the episode).
  --spawn           start the rerun viewer on this machine and stream into it.
  --serve           serve over gRPC with a web viewer (for remote machines); runs until Ctrl-C.
Default: --save ./<dataset>_episode_<N>.rrd (./<dataset>_episodes_<first>-<last>.rrd for several), because it works
on headless machines too.
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view",
        help="browse episodes, scene graphs and information curves in rerun",
        description=VIEW_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("dataset", type=Path, help="LeRobot v3 dataset root (the folder holding meta/info.json)")
    p.add_argument(
        "--episode", type=int, nargs="+", default=[0], metavar="N", help="episode index(es) (default 0)"
    )
    out = p.add_mutually_exclusive_group()
    out.add_argument(
        "--save", type=Path, metavar="FILE.rrd", help="write a .rrd file (see the default above)"
    )
    out.add_argument("--spawn", action="store_true", help="stream into a local rerun viewer")
    out.add_argument("--serve", action="store_true", help="serve over gRPC + web viewer until Ctrl-C")
    p.add_argument("--grpc-port", type=int, help="with --serve (default rerun's 9876)")
    p.add_argument("--web-port", type=int, help="with --serve (default rerun's 9090)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --save file")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)

    q = sub.add_parser(
        "plot",
        help="draw the paper-style figure of one episode of a converted dataset",
        description="The figure of `gfvla graph --plot` (HO mutual information and distance, OO "
        "distance entropy and distance, the coloured segmentation bar), drawn from the gf.* "
        "columns of a dataset written by `gfvla convert`.",
    )
    q.add_argument("dataset", type=Path, help="gfvla-enriched LeRobot v3 dataset root")
    q.add_argument("--episode", type=int, required=True, metavar="N")
    q.add_argument("--out", type=Path, required=True, metavar="FIG.png")
    q.add_argument("--title", default="", help="figure title (default: the episode's task)")
    q.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    q.set_defaults(func=run_plot)


def default_save_path(name: str, episodes: list[int]) -> Path:
    if len(episodes) == 1:
        return Path.cwd() / f"{name}_episode_{episodes[0]}.rrd"
    return Path.cwd() / f"{name}_episodes_{episodes[0]}-{episodes[-1]}.rrd"


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from tqdm import tqdm

    from gfvla_conversion.hub.dataset_source import resolve_dataset
    from gfvla_viewer import output
    from gfvla_viewer.log_episode import log_episode, new_recording
    from gfvla_viewer.reader import open_dataset, read_episode

    source = resolve_dataset(args.dataset)  # a folder, or a Hub repo id read through LeRobot's cache
    meta = replace(open_dataset(source.root), name=source.name)
    episodes = list(dict.fromkeys(args.episode))
    for n in episodes:  # all checked before anything is written
        if not 0 <= n < meta.total_episodes:
            raise GfvlaError(
                f"--episode {n}: {args.dataset} has {meta.total_episodes} episodes "
                f"(0..{meta.total_episodes - 1}); pick one of those"
            )
    path = None
    if not (args.spawn or args.serve):
        path = args.save or default_save_path(meta.name, episodes)
        output.check_output(path, args.force)
    progress = not args.no_progress
    bar = tqdm(total=len(episodes), desc="episodes", unit="ep", disable=not progress or len(episodes) == 1)
    t0 = time.perf_counter()

    def logger(n: int):
        def log(rec):
            log_episode(rec, read_episode(meta, n), progress=progress)
            bar.update(1)

        return log

    recordings = [(new_recording(meta.name, n), logger(n)) for n in episodes]
    if args.spawn:
        output.spawn(recordings)
    elif args.serve:
        output.serve(recordings, args.grpc_port, args.web_port)
    else:
        output.save(recordings, path)
        print(
            f"{args.dataset}: {len(episodes)} episode(s) -> {path} in {time.perf_counter() - t0:.1f} s; "
            f"open it with: rerun {path}",
            file=sys.stderr,
        )
    bar.close()
    return 0


def run_plot(args: argparse.Namespace) -> int:
    from gfvla_viewer.curves import curves_from_episode
    from gfvla_viewer.plotting import plot_figure
    from gfvla_viewer.reader import open_dataset, read_episode

    out = args.out
    if out.suffix.lower() != ".png":
        raise GfvlaError(f"{out}: the figure is a PNG; pass --out {out.with_suffix('.png').name}")
    if out.exists() and not args.force:
        raise GfvlaError(f"{out}: exists; choose another --out path or pass --force")
    if not out.parent.is_dir():
        raise GfvlaError(f"{out}: folder {out.parent} does not exist; create it first")
    from gfvla_conversion.hub.dataset_source import resolve_dataset

    ep = read_episode(open_dataset(resolve_dataset(args.dataset).root), args.episode)
    plot_figure(curves_from_episode(ep, title=args.title), out)
    print(f"{args.dataset} episode {args.episode} -> {out}", file=sys.stderr)
    return 0
