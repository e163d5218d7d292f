"""Seeded hostile variants of a file: byte flips (anywhere, or in the header and parameters), cuts, extremes.

Shared by the reliability tests and by anyone who wants to rerun a bigger sweep, so every
case is reproducible from its seed.
"""

from __future__ import annotations

import numpy as np

KINDS = ("flip-anywhere", "flip-parameters", "cut", "extreme-word")


def mutate(data: bytes, seed: int) -> tuple[str, bytes]:
    """One mutated copy of ``data`` chosen by ``seed``: (kind, bytes)."""
    rng = np.random.default_rng(seed)
    kind = KINDS[seed % len(KINDS)]
    buf = bytearray(data)
    if kind == "flip-anywhere":
        for at in rng.integers(0, len(buf), size=int(rng.integers(1, 5))):
            buf[at] = int(rng.integers(0, 256))
    elif kind == "flip-parameters":
        # the header and parameter section (the first blocks) are where parsers trust sizes
        head = min(len(buf), 512 * (int(buf[0]) + 8) if buf else 0)
        for at in rng.integers(0, max(head, 1), size=int(rng.integers(1, 5))):
            buf[at] = int(rng.integers(0, 256))
    elif kind == "cut":
        buf = buf[: int(rng.integers(0, len(buf)))]
    else:
        # a 16-bit word set to an extreme value (0, 1, 0x7fff, 0x8000, 0xffff) in the first blocks
        at = int(rng.integers(0, min(len(buf) - 1, 512 * 12)))
        value = int(rng.choice([0, 1, 0x7FFF, 0x8000, 0xFFFF]))
        buf[at:at + 2] = value.to_bytes(2, "little")
    return kind, bytes(buf)
