"""Streaming access to ROS 2 bags: one `.mcap` file, or a rosbag2 folder (`metadata.yaml` + split `.mcap` files).

Messages are read chunk by chunk and decoded only on request (`BagMessage.decode`), so nothing holds a whole
bag in memory. A split bag is read file by file in the order `metadata.yaml` lists. Every failure of the
underlying readers becomes one `ConversionError` line naming the file and the fix.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gfvla_conversion.common.errors import ConversionError, first_line

_REPAIR = "re-record it, or repair it with `mcap recover {f} -o repaired.mcap`"


@dataclass
class BagMessage:
    """One message, its CDR payload still encoded."""

    topic: str
    type: str  # normalised ROS 2 type, e.g. sensor_msgs/msg/CompressedImage
    log_time_ns: int
    file: Path
    data: bytes
    _decoder: Callable[[bytes], Any]

    def decode(self) -> Any:
        try:
            return self._decoder(self.data)
        except Exception as exc:  # the CDR decoder raises assorted types on malformed payloads
            raise ConversionError(
                f"{self.file}: a {self.topic} message cannot be decoded as {self.type} "
                f"({type(exc).__name__}: {first_line(exc)}); the bag's schema and data disagree, "
                "re-record it"
            ) from None


def normalise_type(name: str) -> str:
    """`pkg/Type` (ROS 1 style) and `pkg/msg/Type` both become `pkg/msg/Type`."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


@dataclass(frozen=True)
class Bag:
    path: Path  # as given: the .mcap file or the rosbag2 folder
    files: tuple[Path, ...]

    def channels(self) -> dict[str, str]:
        """topic -> normalised message type, over all files."""
        out: dict[str, str] = {}
        for f in self.files:
            with _open(f) as (reader, _):
                try:
                    summary = reader.get_summary()
                    if summary is not None:
                        for ch in summary.channels.values():
                            schema = summary.schemas.get(ch.schema_id)
                            out.setdefault(ch.topic, normalise_type(schema.name) if schema else "<no schema>")
                        continue
                    for schema, ch, _m in reader.iter_messages(log_time_order=False):
                        out.setdefault(ch.topic, normalise_type(schema.name) if schema else "<no schema>")
                except ConversionError:
                    raise
                except Exception as exc:
                    raise _unreadable(f, exc) from None
        return out

    def messages(self, topics: Iterable[str]) -> Iterator[BagMessage]:
        """Messages of `topics`, file by file, each file in log-time order; payloads decoded on request."""
        from mcap_ros2.decoder import DecoderFactory

        topics = sorted(set(topics))
        if not topics:
            return
        for f in self.files:
            factory = DecoderFactory()
            with _open(f) as (reader, _):
                decoders: dict[int, Callable[[bytes], Any]] = {}
                it = iter(reader.iter_messages(topics=topics, log_time_order=True))
                while True:
                    try:
                        item = next(it, None)
                    except Exception as exc:
                        raise _unreadable(f, exc) from None
                    if item is None:
                        break
                    schema, channel, message = item
                    dec = decoders.get(channel.id)
                    if dec is None:
                        dec = _decoder(f, factory, channel, schema)
                        decoders[channel.id] = dec
                    yield BagMessage(
                        channel.topic,
                        normalise_type(schema.name) if schema else "<no schema>",
                        int(message.log_time),
                        f,
                        message.data,
                        dec,
                    )

    def metadata(self) -> dict[str, dict[str, str]]:
        """MCAP metadata records by name (later files win on a repeated name)."""
        out: dict[str, dict[str, str]] = {}
        for f in self.files:
            with _open(f) as (reader, _):
                try:
                    for rec in reader.iter_metadata():
                        out[rec.name] = dict(rec.metadata)
                except Exception as exc:
                    raise _unreadable(f, exc) from None
        return out

    def sha256(self) -> str:
        """sha256 of the bag's bytes: the file, or the split files concatenated in metadata.yaml order."""
        h = hashlib.sha256()
        for f in self.files:
            with open(f, "rb") as fh:
                for block in iter(lambda: fh.read(1 << 20), b""):
                    h.update(block)
        return h.hexdigest()


def _decoder(f: Path, factory: Any, channel: Any, schema: Any) -> Callable[[bytes], Any]:
    try:
        dec = factory.decoder_for(channel.message_encoding, schema)
    except Exception as exc:
        raise ConversionError(
            f"{f}: the schema of {channel.topic} cannot be parsed ({first_line(exc)}); "
            "record with ros2msg schemas (IDL is not supported)"
        ) from None
    if dec is None:
        enc = schema.encoding if schema else "none"
        raise ConversionError(
            f"{f}: {channel.topic} is {channel.message_encoding!r} with schema encoding {enc!r}; "
            "only ROS 2 CDR messages with ros2msg schemas can be read, re-record with rosbag2"
        )
    return dec


def _unreadable(f: Path, exc: BaseException) -> ConversionError:
    return ConversionError(
        f"{f}: unreadable or truncated MCAP ({type(exc).__name__}: {first_line(exc)}); " + _REPAIR.format(f=f)
    )


class _open:
    """Context manager: (reader, file handle) for one .mcap file, with open errors as ConversionError."""

    def __init__(self, f: Path):
        self.f = f

    def __enter__(self):
        from mcap.reader import make_reader

        try:
            self.fh = open(self.f, "rb")
        except OSError as exc:
            raise ConversionError(
                f"{self.f}: cannot be opened ({exc.strerror}); check the path and permissions"
            ) from None
        try:
            reader = make_reader(self.fh)
        except Exception as exc:
            self.fh.close()
            if type(exc).__name__ == "InvalidMagic":
                raise ConversionError(
                    f"{self.f}: not an MCAP file (bad magic bytes); pass a ROS 2 .mcap file or "
                    "a rosbag2 folder (sqlite3 .db3 bags: `ros2 bag convert` them to mcap)"
                ) from None
            raise _unreadable(self.f, exc) from None
        return reader, self.fh

    def __exit__(self, *exc: Any) -> None:
        self.fh.close()


def open_bag(path: str | Path) -> Bag:
    """A `.mcap` file or a rosbag2 folder; the folder's `metadata.yaml` decides the files and their order."""
    path = Path(path)
    if path.is_file():
        return Bag(path, (path,))
    if not path.is_dir():
        raise ConversionError(f"{path}: no such file or folder; pass a .mcap file or a rosbag2 folder")
    meta = path / "metadata.yaml"
    if not meta.is_file():
        mcaps = sorted(p.name for p in path.glob("*.mcap"))
        hint = f" (it holds {mcaps}: pass one file, or" if mcaps else " ("
        raise ConversionError(
            f"{path}: rosbag2 folder without metadata.yaml{hint} regenerate it with "
            f"`ros2 bag reindex {path}`)"
        )
    try:
        info = yaml.safe_load(meta.read_text())
    except yaml.YAMLError as exc:
        raise ConversionError(
            f"{meta}: not valid YAML ({first_line(exc)}); regenerate it with `ros2 bag reindex {path}`"
        ) from None
    info = (info or {}).get("rosbag2_bagfile_information") if isinstance(info, dict) else None
    if not isinstance(info, dict):
        raise ConversionError(
            f"{meta}: no rosbag2_bagfile_information mapping; regenerate it with `ros2 bag reindex {path}`"
        )
    storage = info.get("storage_identifier", "mcap")
    if storage != "mcap":
        raise ConversionError(
            f"{meta}: storage {storage!r} is not mcap; convert the bag with `ros2 bag convert` "
            "to storage mcap"
        )
    if str(info.get("compression_mode", "") or "").upper() == "FILE":
        raise ConversionError(
            f"{meta}: files are compressed whole (compression_mode FILE); decompress them with "
            "`ros2 bag decompress` first"
        )
    rel = info.get("relative_file_paths")
    if not isinstance(rel, list) or not rel or not all(isinstance(r, str) for r in rel):
        raise ConversionError(
            f"{meta}: relative_file_paths lists no files; regenerate it with `ros2 bag reindex {path}`"
        )
    # rosbag2 before Humble wrote paths relative to the folder's parent (they start with the folder name).
    files = tuple(
        path / r if (path / r).is_file() or not (path.parent / r).is_file() else path.parent / r for r in rel
    )
    missing = [str(f.name) for f in files if not f.is_file()]
    if missing:
        raise ConversionError(
            f"{path}: metadata.yaml lists {missing}, which are not in the folder; restore them "
            f"or regenerate metadata.yaml with `ros2 bag reindex {path}`"
        )
    return Bag(path, files)


COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE_TYPES = (COMPRESSED_IMAGE, "sensor_msgs/msg/Image")
_RAW_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}


def decode_image(msg: Any, type_: str, where: str) -> np.ndarray:
    """A CompressedImage (JPEG/PNG) or Image (rgb8/bgr8/rgba8/bgra8/mono8) message as HWC uint8 RGB."""
    import cv2

    if type_ == COMPRESSED_IMAGE:
        buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR) if len(buf) else None
        if img is None:
            raise ConversionError(
                f"{where}: compressed image (format {msg.format!r}) cannot be decoded; only "
                "JPEG and PNG frames are read, re-record with image_transport 'compressed'"
            )
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    enc = msg.encoding
    ch = _RAW_CHANNELS.get(enc)
    if ch is None:
        raise ConversionError(
            f"{where}: raw image encoding {enc!r} is not one of {list(_RAW_CHANNELS)}; "
            "publish rgb8/bgr8 or compressed JPEG"
        )
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if step < w * ch or len(data) < h * step:
        raise ConversionError(
            f"{where}: raw image holds {len(data)} bytes, too few for {h}x{w} {enc} with step "
            f"{step}; the publisher wrote a broken Image"
        )
    img = data[: h * step].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    if enc == "mono8":
        return np.repeat(img, 3, axis=2)
    if enc.startswith("bgr"):
        img = img[:, :, 2::-1]
    return np.ascontiguousarray(img[:, :, :3])


class BagFrames:
    """`FrameSource` of one image topic on the episode grid: frame i is image message `indices[i]` of that
    topic (its index in log-time order). Iterating decodes each needed message once: from `kept` (that topic's
    `(file, decoded CompressedImage)` pairs in log-time order, kept by the reader's pass) when given,
    otherwise from a new pass over the bag. The indices need not increase (a stream put in stamp order picks
    messages slightly out of log order): an image needed by a later frame is held until that frame."""

    def __init__(
        self, bag: Bag, topic: str, indices: np.ndarray, height: int, width: int, kept: list | None = None
    ):
        self.bag, self.topic = bag, topic
        self.indices = indices
        self.height, self.width = height, width
        self.kept = kept

    def __len__(self) -> int:
        return int(len(self.indices))

    def _messages(self) -> Iterator[tuple[Path, str, Callable[[], Any]]]:
        """(file, type, decode) of the topic's messages in log-time order; `decode()` gives the message."""
        if self.kept is not None:
            for f, msg in self.kept:
                yield f, COMPRESSED_IMAGE, (lambda msg=msg: msg)
            return
        for m in self.bag.messages([self.topic]):
            yield m.file, m.type, m.decode

    def __iter__(self) -> Iterator[np.ndarray]:
        wanted = [int(k) for k in self.indices]
        i, n = 0, len(wanted)
        uses: dict[int, int] = {}  # message index -> frames still to take it
        for k in wanted:
            uses[k] = uses.get(k, 0) + 1
        held: dict[int, np.ndarray] = {}
        for k, (f, type_, decode) in enumerate(self._messages()):
            if i >= n:
                return
            if k not in uses:
                continue
            where = f"{f}: {self.topic} message {k}"
            img = decode_image(decode(), type_, where)
            if img.shape[:2] != (self.height, self.width):
                raise ConversionError(
                    f"{where} is {img.shape[1]}x{img.shape[0]}, the stream started at "
                    f"{self.width}x{self.height}; a camera stream must keep one size"
                )
            held[k] = img
            while i < n and wanted[i] in held:
                m = wanted[i]
                yield held[m]
                uses[m] -= 1
                if not uses[m]:
                    del held[m]
                i += 1
        if i < n:
            raise ConversionError(
                f"{self.bag.path}: {self.topic} ended after fewer messages than when first read; "
                "the bag changed while converting, convert it again"
            )
