"""`gfvla guard-stats DATA --out VIEW`: the dataset with normalization statistics any LeRobot policy can trust.

LeRobot normalizes a policy's inputs with the dataset's `meta/stats.json`, and a component that is constant up to
noise (std ~1e-4) turns a millimetre into tens of standard deviations at evaluation (gfvla_dataset/stats_guard.py).
This command never edits DATA: it writes VIEW, a dataset folder whose `meta/` is a copy of DATA's with the inputs'
scale floored in `stats.json` (and what was changed in `meta/gfvla_stats_guard.json`), and whose `data/` and
`videos/` are links to DATA's. Train any policy on it (`--dataset.root=VIEW`); the statistics go into the
checkpoint's normalizer, so `lerobot-eval` uses them too.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
from pathlib import Path

from gfvla_data.errors import GfvlaError

GUARD_FILE = "gfvla_stats_guard.json"


def add_parser(sub: argparse._SubParsersAction) -> None:
    from gfvla_dataset.stats_guard import DEFAULT_FLOOR, GUARDED_INPUTS

    p = sub.add_parser(
        "guard-stats",
        help="write a view of a dataset whose normalization statistics cannot explode on constant inputs",
        description="Write VIEW: DATA's meta/ with the inputs' std (and min/max, quantile ranges) raised to at "
        "least --floor, and links to DATA's data/ and videos/. Train any LeRobot policy with "
        "--dataset.root=VIEW. DATA is not changed.",
    )
    p.add_argument(
        "dataset", type=Path, help="a LeRobot dataset folder (holds meta/info.json and meta/stats.json)"
    )
    p.add_argument("--out", type=Path, required=True, help="the view to write (must not exist)")
    p.add_argument(
        "--floor",
        type=float,
        default=DEFAULT_FLOOR,
        help=f"smallest std kept, in the feature's units (default {DEFAULT_FLOOR}: 1 cm, 10 mrad)",
    )
    p.add_argument(
        "--features",
        default=",".join(GUARDED_INPUTS),
        help="comma-separated features to guard (default: %(default)s)",
    )
    p.set_defaults(func=run)


def _read_json(path: Path, what: str) -> dict:
    if not path.is_file():
        raise GfvlaError(f"{path}: missing; pass a LeRobot dataset folder that has {what}")
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise GfvlaError(
            f"{path}: cannot be read ({exc}); recompute it with lerobot-edit-dataset "
            "--operation.type recompute_stats"
        ) from None


def write_view(dataset: Path, out: Path, floor: float, features: list[str]) -> list:
    """Writes the view (all or nothing) and returns the components whose scale was raised."""
    from gfvla_dataset.stats_guard import guard_stats

    dataset = dataset.resolve()
    info = _read_json(dataset / "meta" / "info.json", "meta/info.json")
    stats = _read_json(dataset / "meta" / "stats.json", "meta/stats.json")
    if not floor > 0:
        raise GfvlaError(f"--floor {floor}: must be positive (it is the smallest std a policy divides by)")
    unknown = [f for f in features if f not in info.get("features", {})]
    if unknown:
        raise GfvlaError(
            f"--features {','.join(unknown)}: not in {dataset}/meta/info.json; choose among "
            f"{sorted(k for k in stats)}"
        )
    if out.exists() or out.is_symlink():
        raise GfvlaError(f"{out}: exists; choose a new folder for the view")
    if not out.parent.is_dir():
        raise GfvlaError(f"{out}: folder {out.parent} does not exist; create it first")
    guarded, raised = guard_stats(stats, floor=floor, keys=features, features=info.get("features"))
    partial = out.with_name(out.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    try:
        partial.mkdir()
        for entry in sorted(dataset.iterdir()):
            if entry.name == "meta":
                shutil.copytree(entry, partial / "meta", symlinks=True)
            elif entry.is_dir():
                os.symlink(entry, partial / entry.name, target_is_directory=True)
        (partial / "meta" / "stats.json").write_text(json.dumps(guarded, indent=4))
        (partial / "meta" / GUARD_FILE).write_text(
            json.dumps(
                {
                    "source": str(dataset),
                    "floor": floor,
                    "features": features,
                    "raised": [c.to_dict() for c in raised],
                },
                indent=2,
            )
        )
        partial.rename(out)
    except OSError as exc:
        shutil.rmtree(partial, ignore_errors=True)
        raise GfvlaError(
            f"{out}: the view could not be written ({exc.strerror or exc}); nothing was left "
            "behind, DATA is unchanged"
        ) from None
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return raised


def run(args: argparse.Namespace) -> int:
    features = [f.strip() for f in args.features.split(",") if f.strip()]
    raised = write_view(args.dataset, args.out, args.floor, features)
    print(
        f"{args.out}: a view of {args.dataset} with the scale of {len(raised)} input component(s) raised to "
        f"{args.floor:g}"
    )
    for c in raised:
        print(f"  {c.feature} {c.name}: std {c.std:.3g} -> {c.floor:g}")
    print(f"train on it with --dataset.root={args.out} (the dataset's own files are linked, not copied)")
    return 0
