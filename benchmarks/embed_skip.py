"""For measurement only: LeRobot's per-episode `embed_images` skipped where it changes nothing, or run as shipped,
inside a `with` block (one thread, not nested).

gfvla's writer skips it on datasets with nothing to embed (`gfvla_conversion.embed_noop`); the benchmarks' plain
LeRobot loop runs it as LeRobot ships it unless it is inside `skip_noop_embed()`, which installs the same skip.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator


@contextmanager
def skip_noop_embed() -> Iterator[None]:
    """While active, LeRobot's dataset writer skips `embed_images` on datasets with nothing to embed."""
    import lerobot.datasets.dataset_writer as dw

    from gfvla_conversion import embed_noop

    before = dw.embed_images
    embed_noop.install()
    try:
        yield
    finally:
        dw.embed_images = before


@contextmanager
def lerobot_embed() -> Iterator[None]:
    """While active, LeRobot's dataset writer runs its own `embed_images` on every episode."""
    import lerobot.datasets.dataset_writer as dw

    from gfvla_conversion import embed_noop

    before = dw.embed_images
    dw.embed_images = embed_noop.lerobot_embed_images()
    try:
        yield
    finally:
        dw.embed_images = before
