"""Putting one stream's messages in stamp order (pure numpy, no I/O).

A bag lists a stream's messages in log-time order, but their header stamps (sensor time) need not follow it:
several publishing threads, driver jitter and stamps taken before the message is logged make a stamp land a
millisecond or two before the one logged ahead of it. A message at most `tolerance_s` behind the latest stamp
logged before it is put back in its place by stamp; one further behind (a clock reset goes back by seconds) is
refused by the caller. Of messages with the same stamp the first logged is kept and the others are counted.
A stream already in increasing order is left exactly as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Driver jitter on real robots and the simulated recorder's clocks stay within a few ms; 50 ms is five periods
# of a 100 Hz stream and far below a clock reset (seconds).
DEFAULT_STAMP_TOLERANCE_S = 0.05


@dataclass(frozen=True)
class StampOrder:
    """How a stream's messages (log-time order) become a stream in increasing stamp order."""

    keep: np.ndarray | None  # message indices in stamp order (duplicates dropped); None: already in order
    reordered: int  # messages logged after a message with a later stamp
    largest_step_back_s: float  # the furthest a message's stamp lies behind the latest one logged before it
    duplicates: int  # messages dropped because an earlier-logged one has the same stamp

    @property
    def changed(self) -> bool:
        return self.keep is not None

    def to_dict(self, tolerance_s: float) -> dict:
        return {
            "reordered": self.reordered,
            "largest_step_back_s": round(self.largest_step_back_s, 9),
            "duplicates_dropped": self.duplicates,
            "tolerance_s": tolerance_s,
        }


@dataclass(frozen=True)
class StepBack:
    """The first message whose stamp lies further behind an earlier-logged one than the tolerance."""

    index: int  # the late message
    ahead: int  # the earlier-logged message with the latest stamp before it
    step_back_s: float


IN_ORDER = StampOrder(None, 0, 0.0, 0)


def stamp_order(stamps_ns: np.ndarray, tolerance_s: float) -> StampOrder | StepBack:
    """The stamp order of a stream whose stamps (int64 ns, in log-time order) step back by at most
    `tolerance_s`, or the first message that steps back further."""
    ts = np.asarray(stamps_ns, dtype=np.int64)
    if len(ts) < 2 or bool(np.all(np.diff(ts) > 0)):
        return IN_ORDER
    latest = np.maximum.accumulate(ts)
    behind = np.zeros(len(ts), dtype=np.int64)
    behind[1:] = latest[:-1] - ts[1:]  # > 0: logged after a later stamp; 0: repeats the latest stamp
    beyond = np.flatnonzero(behind > int(round(tolerance_s * 1e9)))
    if len(beyond):
        i = int(beyond[0])
        ahead = int(np.flatnonzero(ts[:i] == latest[i - 1])[0])
        return StepBack(i, ahead, float(behind[i]) / 1e9)
    order = np.argsort(ts, kind="stable")  # equal stamps keep their log order: the first logged comes first
    sorted_ts = ts[order]
    first = np.ones(len(ts), dtype=bool)
    first[1:] = sorted_ts[1:] != sorted_ts[:-1]
    return StampOrder(
        keep=order[first],
        reordered=int(np.count_nonzero(behind > 0)),
        largest_step_back_s=float(behind.max()) / 1e9,
        duplicates=int(len(ts) - np.count_nonzero(first)),
    )
