"""The frames a policy's delta timestamps ask for, read from memory.

For every sample, LeRobot 0.6.1's `DatasetReader._query_hf_dataset` reads each delta-indexed key (`action` for a
chunk of 10) as `hf_dataset[key][indices]`. With `datasets` 4, `hf_dataset[key]` builds a column view that
deep-copies the dataset's features, all of them (a gfvla dataset has 23 columns, some nested), before the 10 rows
are formatted: about 17 ms per sample on this CPU, 90 % of the sample's time and a third of a small policy's
training step. Here each such key's whole column is read once per reader, as one Arrow column turned into the
tensor LeRobot's formatting gives row by row, and a sample's frames are indexed from it: the same tensors, in the
same dtype.

A reader whose `hf_dataset` is replaced (another episode selection) gets its columns again; a key whose column
cannot be stacked (not a fixed-shape tensor) goes through LeRobot's own code.
"""

from __future__ import annotations

import torch

_ORIGINAL = None
_UNSTACKABLE = object()


def _query_hf_dataset(self, query_indices: dict[str, list[int]]) -> dict:
    dataset = self.hf_dataset
    cache = self.__dict__.get("_gfvla_columns")
    if cache is None or cache[0] is not dataset:
        cache = (dataset, {})
        self.__dict__["_gfvla_columns"] = cache
    columns = cache[1]
    result: dict = {}
    rest: dict[str, list[int]] = {}
    for key, q_idx in query_indices.items():
        if key in self._meta.video_keys:
            continue
        column = columns.get(key)
        if column is None:
            column = columns[key] = _column(dataset, key)
        if column is _UNSTACKABLE:
            rest[key] = q_idx
            continue
        relative = (
            q_idx
            if self._absolute_to_relative_idx is None
            else [self._absolute_to_relative_idx[idx] for idx in q_idx]
        )
        result[key] = column[torch.as_tensor(relative, dtype=torch.long)]
    if rest:
        result.update(_ORIGINAL(self, rest))
    return result


def _column(dataset, key: str):
    """The key's rows as LeRobot's transform gives them (`torch.tensor` of each row's list: floats in torch's
    default dtype, integers as int64), stacked; _UNSTACKABLE for anything but a column of numbers or of
    fixed-length lists of numbers. Read as one Arrow column (the dataset's rows, in its order), not row by row:
    formatting 43,000 rows one at a time takes about 40 s."""
    import pyarrow as pa

    try:
        column = dataset.with_format("arrow", columns=[key])[:][key].combine_chunks()
    except (KeyError, TypeError, ValueError):
        return _UNSTACKABLE
    if len(column) == 0 or column.null_count:
        return _UNSTACKABLE
    kind = column.type
    if pa.types.is_list(kind) or pa.types.is_large_list(kind) or pa.types.is_fixed_size_list(kind):
        lengths = column.value_lengths().to_numpy(zero_copy_only=False)
        if (lengths != lengths[0]).any() or column.values.null_count:
            return _UNSTACKABLE  # rows of different lengths do not stack: LeRobot's code says so
        kind, values = column.type.value_type, column.flatten().to_numpy(zero_copy_only=False)
        values = values.reshape(len(column), int(lengths[0]))
    else:
        values = column.to_numpy(zero_copy_only=False)
    if pa.types.is_floating(kind):
        return torch.from_numpy(values.copy()).to(torch.get_default_dtype())
    if pa.types.is_integer(kind):
        return torch.from_numpy(values.astype("int64"))
    if pa.types.is_boolean(kind):
        return torch.from_numpy(values.astype(bool))
    return _UNSTACKABLE


def replace() -> None:
    global _ORIGINAL
    from lerobot.datasets.dataset_reader import DatasetReader

    if _ORIGINAL is None:
        _ORIGINAL = DatasetReader._query_hf_dataset
        DatasetReader._query_hf_dataset = _query_hf_dataset


def restore() -> None:
    global _ORIGINAL
    from lerobot.datasets.dataset_reader import DatasetReader

    if _ORIGINAL is not None:
        DatasetReader._query_hf_dataset = _ORIGINAL
        _ORIGINAL = None


def replaced() -> bool:
    return _ORIGINAL is not None
