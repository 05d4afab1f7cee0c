"""The engine's one configuration dataclass, with the paper's defaults.

Choices the paper leaves open are explicit fields; each is documented here and covered by a test.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from gfvla_data.errors import ConfigError
from gfvla_data.fileio import read_document

WindowMode = Literal["centered", "causal"]
TrendRule = Literal["majority", "slope"]
Estimator = Literal["plugin", "miller_madow"]
EooPartner = Literal["nearest", "last_placed"]


@dataclass(frozen=True)
class EngineConfig:
    """Parameters of feature extraction and the interaction state machine.

    Paper defaults: window 1 s, quantum 1 cm, MI threshold 0.05, hand-object distance 0.15 m, object-object
    distance 0.2 m, "decreasing" judged over the last 20 samples.
    """

    window_s: float = 1.0
    """Sliding-window length in seconds; the window holds round(fps * window_s) samples (at least 2)."""
    quantum_m: float = 0.01
    """Position quantum: a coordinate x becomes the symbol floor(x / quantum_m) (world/table frame origin)."""
    mi_threshold: float = 0.05
    """Hand-object mutual information (nats, summed over axes) above which motion counts as coupled."""
    ho_distance_m: float = 0.15
    """Hand-object reach `d_th`: an HO interaction needs the window's mean distance at most this."""
    oo_distance_m: float = 0.2
    """Object-object distance `d_oo` for E-OO / T-OO."""
    trend_samples: int = 20
    """A signal is "decreasing" judged over this many most recent samples."""
    trend_rule: TrendRule = "majority"
    """"majority": more than half of the consecutive differences are negative (the paper's words);
    "slope": the least-squares slope is negative."""
    window_mode: WindowMode = "centered"
    """"centered" (offline, truncated at both ends) or "causal" (trailing window, for online use)."""
    planar: bool = False
    """Use only x and y (the paper's table-top tasks); z is ignored for entropy, MI and distances."""
    estimator: Estimator = "plugin"
    """Entropy/MI estimator: plug-in (the paper) or Miller-Madow bias-corrected (MI clipped at 0)."""
    smoothing_samples: int = 5
    """Centred moving-average length applied to positions before quantization; 1 = none (the paper's literal
    rule). Default 5 samples (1/6 s at 30 fps): it divides sensor noise by about 2.2."""
    deadband_m: float = 0.003
    """Dead-band (hysteresis) quantization margin: a coordinate's symbol changes only when it goes this far past
    its bin's edge, so a resting block's sensor noise does not flicker across bin edges (with plug-in MI a single
    flicker while the hand moves reads as Coupled-Motion); 0 = plain floor (the paper's literal rule). Default 3 mm:
    over 3 sigma of 2 mm noise after the 5-sample average, yet small enough that the last millimetres of a
    set-down still change the symbol promptly (a wider band delays Docked). See `gfvla_data.denoise` and
    docs/engine.md, "Noise"."""
    confirm_eoo_by_release: bool = True
    """Offline only: an E-OO run that ends without the hand docking or releasing the manipulated object near
    the other object (a pass-by) is relabelled T-OO. See docs/engine.md, "Pass-bys"."""
    rigid_coupling: bool = True
    """Coupled-Motion also needs rigid coupling (the paper's premise X = R Y + T): the windowed entropy of the
    quantized hand-object offset at most `rigid_ratio` times the object's own position entropy. Two monotonic
    motions inside one window (a hand retreating while the other hand carries the block, a hand reaching in just
    after the block stopped) share high plug-in MI without moving together; false = MI alone (the paper)."""
    rigid_ratio: float = 0.5
    """See `rigid_coupling`; measured in docs/engine.md, "Rigid coupling"."""
    refine_boundaries: bool = True
    """Offline only: move each detected relation boundary, within half a window, to the frame where the signal
    changes (motion onset and stop of the block, instantaneous distance crossing `ho_distance_m` /
    `oo_distance_m`); false = boundaries where the windowed measures put them (the paper). See
    `gfvla_data.boundaries` and docs/engine.md, "Boundaries"."""
    eoo_partner: EooPartner = "last_placed"
    """Which block a placement's E-OO relates the manipulated block to when several are within `oo_distance_m`:
    "nearest" (the paper) or "last_placed": the block a hand let go of most recently, else the nearest. An assembly
    grows from the piece placed last; when a block goes into a letter or onto a triangle of cubes, the nearest
    centre is often another piece of the structure (or one of several at the same distance), not the one the
    placement was made against. See docs/engine.md, "Placement partner"."""
    eoo_partner_stays: bool = True
    """Offline only: an E-OO whose background block a hand moves later (after the relation ends) becomes T-OO: a
    block that is taken up later was waiting to be used, not what the placement was made against (the first block
    of a letter set down within `oo_distance_m` of a block still waiting in the start row); false = the paper. See
    docs/engine.md, "Placement partner"."""
    min_segment_s: float = 0.0
    """Interaction primitives shorter than this are dropped from the segmentation."""
    online: bool = False
    """The bounded-latency online engine (`gfvla_data.online`): each frame's relations are decided from the
    samples up to that frame (and at most `lookahead_frames` after it), with onset, stop, reach and approach
    detectors on the instantaneous signals deciding when a relation changes; the windowed measures (trailing
    windows: needs `window_mode: causal`) still give every edge its MI and the dataset its information columns.
    The offline-only rules (`refine_boundaries`, `confirm_eoo_by_release`, `eoo_partner_stays`) do not apply.
    See docs/engine.md, "Online"."""
    lookahead_frames: int = 0
    """Online only: how many frames after a frame may still change its relations (a motion onset or stop found
    a few frames late is dated back by at most this many frames); the graph of frame t is final once frame
    t + lookahead_frames has been seen. 0 = decided at the frame itself."""

    def window_samples(self, fps: float) -> int:
        return max(2, int(round(fps * self.window_s)))

    def validate(self, source: str = "config") -> None:
        for f in dataclasses.fields(self):
            # YAML hands over whatever it parsed: `1e-2` (no dot) is a string, `no` is False; refuse wrong
            # types here rather than let them fail (or silently count as true) deep in the engine.
            value, default = getattr(self, f.name), f.default
            if isinstance(default, bool):
                ok, want = isinstance(value, (bool, np.bool_)), "true or false"
            elif isinstance(default, int):
                ok, want = (
                    isinstance(value, numbers.Integral) and not isinstance(value, bool),
                    "a whole number",
                )
            elif isinstance(default, float):
                ok, want = isinstance(value, numbers.Real) and not isinstance(value, bool), "a number"
                if ok and not math.isfinite(value):
                    raise ConfigError(
                        f"{source}: {f.name}={value!r} is out of range (not finite); see EngineConfig docs"
                    )
            else:
                ok, want = isinstance(value, str), "a string"
            if not ok:
                raise ConfigError(
                    f"{source}: {f.name}={value!r} ({type(value).__name__}) must be {want}; "
                    "see EngineConfig docs"
                )
        checks = {
            "window_s": self.window_s > 0,
            "quantum_m": self.quantum_m > 0,
            "mi_threshold": self.mi_threshold >= 0,
            "ho_distance_m": self.ho_distance_m > 0,
            "oo_distance_m": self.oo_distance_m > 0,
            "trend_samples": self.trend_samples >= 2,
            "smoothing_samples": self.smoothing_samples >= 1,
            "deadband_m": self.deadband_m >= 0,
            "rigid_ratio": self.rigid_ratio >= 0,
            "min_segment_s": self.min_segment_s >= 0,
            "lookahead_frames": self.lookahead_frames >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ConfigError(
                    f"{source}: {name}={getattr(self, name)!r} is out of range; see EngineConfig docs"
                )
        enums = {
            "trend_rule": TrendRule,
            "window_mode": WindowMode,
            "estimator": Estimator,
            "eoo_partner": EooPartner,
        }
        for name, lit in enums.items():
            allowed = lit.__args__
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{source}: {name}={getattr(self, name)!r} is not one of {list(allowed)}")
        if self.online and self.window_mode != "causal":
            raise ConfigError(
                f"{source}: online: true needs window_mode: causal (the online engine sees no sample after a "
                "frame); set window_mode: causal or online: false"
            )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict, source: str = "config") -> EngineConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"{source}: unknown option(s) {unknown}; known options are {sorted(names)}")
        cfg = cls(**data)
        cfg.validate(source)
        return cfg

    @classmethod
    def from_file(cls, path: str | Path) -> EngineConfig:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(
                f"{path}: cannot read config (no such file); pass an existing YAML or JSON file"
            )
        data = read_document(path, "auto", ConfigError, label="YAML/JSON")
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a mapping of option: value, got {type(data).__name__}")
        return cls.from_dict(data, source=str(path))
