"""One chunk of a run: read -> analyze -> write every source of the chunk into one dataset, then its manifest,
then the rename that completes it (what every rank does for each of its chunks)."""

from __future__ import annotations

import time
from contextlib import closing

from gfvla_conversion.common.environment_errors import classify as classify_environment
from gfvla_conversion.common.errors import WriteFailure, naming, one_line
from gfvla_conversion.common.prefetch import prefetched
from gfvla_conversion.lerobot_changes.streaming_encoder import EncoderUnreadable
from gfvla_conversion.run.chunk_manifest import (
    ChunkManifest,
    SourceResult,
    discard_chunk,
    read_manifest,
    write_manifest,
    write_progress,
)
from gfvla_conversion.run.run_spec import RunSpec
from gfvla_conversion.run.sources import read_source
from gfvla_conversion.write.background_import import writer_class
from gfvla_conversion.write.encoding import EncodingOptions
from gfvla_data.errors import GfvlaError


def convert_chunk(spec: RunSpec, c: int, on_source=None) -> list[SourceResult]:
    """Convert chunk `c` of the run (nothing to do when it is complete).

    A source error in fail mode propagates (the chunk is discarded); in skip mode it is recorded in the
    manifest and nothing of that source is kept. `on_source(result)` is called after each source."""
    from gfvla_conversion.readers.timebase import to_dataset_frames
    from gfvla_data.pipeline import analyze

    if read_manifest(spec, c) is not None:
        return [SourceResult(i, spec.sources[i].path, "done") for i in spec.chunks[c]]
    discard_chunk(spec, c)
    cfg, dataset_spec = spec.engine(), spec.dataset_spec()
    probed = spec.probe_skipped()
    writer = None
    results: list[SourceResult] = []
    try:

        def read(i: int):
            episode = read_source(spec.kind, spec.sources[i].path, spec.reader, spec.time_base)
            analysis = analyze(episode.tracks, cfg, episode.instruction)
            return to_dataset_frames(episode, analysis)  # source rate -> dataset rate

        t0 = time.perf_counter()
        with closing(prefetched([i for i in spec.chunks[c] if i not in probed], read)) as ahead:
            for i, take in ahead:
                s = spec.sources[i]
                # Here rather than up front: the first source is read (in the background) while LeRobot is
                # imported, and outside the source's `try`: a failing import stops the run, it does not skip the source.
                writer_type = writer_class()

                try:
                    episode, analysis = (
                        take()
                    )  # read (perception, engine) while the previous source was written
                    if writer is None:
                        writer = writer_type(
                            spec.chunk_dir(c),
                            dataset_spec,
                            repo_id=f"local/{spec.chunk_dir(c).name}",
                            engine_config=cfg,
                            encoder_threads=spec.encoder_threads,
                            encoding=EncodingOptions.from_dict(spec.encoding),
                        )
                    try:
                        writer.add_episode(episode, analysis)
                    except GfvlaError:
                        raise  # the writer's verdict on this source (its frames do not fit the dataset)
                    except Exception as exc:  # noqa: BLE001 -- LeRobot, the encoders, the disk: not the source's fault
                        raise classify_environment(exc, spec.partial) or WriteFailure(s.path, exc) from exc
                    r = SourceResult(
                        i,
                        s.path,
                        "converted",
                        1,
                        episode.num_frames,
                        time.perf_counter() - t0,
                        detection_rate=dict(episode.detection_rate),
                        stamp_order=dict(episode.metadata.get("stamp_order") or {}),
                    )
                except (WriteFailure, EncoderUnreadable):  # not this source's fault: the run stops
                    raise
                except Exception as exc:  # noqa: BLE001 -- every source error is reported or stops the run
                    env = classify_environment(exc, spec.partial)
                    if (
                        env is not None
                    ):  # the machine's fault (disk full, read-only...): stop, never blame the source
                        raise env from None
                    msg = one_line(exc)
                    if spec.on_error == "fail":
                        raise GfvlaError(naming(s.path, msg)) from None
                    r = SourceResult(i, s.path, "skipped", error=msg, seconds=time.perf_counter() - t0)
                results.append(r)
                write_progress(spec, c, len(results))
                if on_source is not None:
                    on_source(r)
                t0 = time.perf_counter()
        write_manifest(spec, ChunkManifest.from_results(c, spec.chunks[c], results))
        if writer is not None:
            writer.close()  # finalize, gf parts, rename <chunk>.partial -> <chunk>: the chunk is complete
    except BaseException:
        if writer is not None:
            writer.abort()
        spec.manifest_file(c).unlink(missing_ok=True)
        raise
    spec.progress_file(c).unlink(missing_ok=True)
    return results


def rank_chunks(spec: RunSpec, rank: int, world: int) -> range:
    """The chunks rank `rank` of `world` converts: rank, rank + world, ... (every rank the same share)."""
    return range(rank, len(spec.chunks), world)
