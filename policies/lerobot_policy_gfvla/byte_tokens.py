"""The byte tokenizer: one token per UTF-8 byte, no vocabulary file, nothing to download.

Ids: 0 pad, 1 plan start, 2 end of text, byte b -> b + 3. They coincide with LLaMA-2's own ids (<unk>, <s>, </s>,
then the byte-fallback tokens <0x00>..<0xFF>), so a pretrained LLaMA-2 backbone reads these ids as the bytes they
are; the in-code backbone has exactly this vocabulary.
"""

from __future__ import annotations

import torch

PAD_ID = 0
PLAN_START_ID = 1
EOS_ID = 2
BYTE_OFFSET = 3
VOCAB_SIZE = BYTE_OFFSET + 256


def encode(text: str) -> list[int]:
    return [b + BYTE_OFFSET for b in text.encode("utf-8")]


def decode(ids) -> str:
    """Bytes up to the first end-of-text id; ids that are not bytes are skipped, invalid UTF-8 is replaced."""
    out = bytearray()
    for i in ids:
        i = int(i)
        if i == EOS_ID:
            break
        if BYTE_OFFSET <= i < VOCAB_SIZE:
            out.append(i - BYTE_OFFSET)
    return out.decode("utf-8", errors="replace")


def pad_right(seqs: list[list[int]], length: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(ids, mask) of shape (B, length or the longest), right-padded with PAD_ID; mask is bool."""
    n = max((len(s) for s in seqs), default=0) if length is None else length
    ids = torch.full((len(seqs), n), PAD_ID, dtype=torch.long)
    mask = torch.zeros((len(seqs), n), dtype=torch.bool)
    for i, s in enumerate(seqs):
        ids[i, : len(s)] = torch.tensor(s[:n], dtype=torch.long)
        mask[i, : len(s)] = True
    return ids, mask
