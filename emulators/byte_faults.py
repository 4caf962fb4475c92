"""Byte-stream damage for the emulators: flipped, dropped and garbage bytes (seeded, reproducible).

A serial line without checksums damages bytes silently; these are the faults
the MotionNode emulator applies to each outgoing frame (probabilities per byte
and per frame).  Hits are drawn by geometric skipping: one random draw per
damaged byte, not per byte.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field


@dataclass
class Faults:
    """Damage applied to the outgoing byte stream (probabilities per byte / per frame)."""

    flip_prob: float = 0.0  # per byte: replaced by a different random byte
    drop_prob: float = 0.0  # per byte: left out
    garbage_prob: float = 0.0  # per frame: a burst of random bytes before it
    garbage_max: int = 64  # burst length 1..garbage_max
    seed: int = 0
    counts: dict[str, int] = field(default_factory=lambda: {"flipped": 0, "dropped": 0, "garbage_bytes": 0, "damaged_frames": 0})

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)

    @property
    def active(self) -> bool:
        return bool(self.flip_prob or self.drop_prob or self.garbage_prob)

    def apply(self, frame: bytes) -> bytes:
        if not self.active:
            return frame
        rng = self._rng
        out = bytearray()
        if self.garbage_prob and rng.random() < self.garbage_prob:
            n = rng.randint(1, self.garbage_max)
            out += rng.randbytes(n)
            self.counts["garbage_bytes"] += n
        damaged = False
        if self.flip_prob or self.drop_prob:
            body = bytearray(frame)
            # geometric skipping: one random draw per damaged byte, not per byte
            for prob, kind in ((self.flip_prob, "flipped"), (self.drop_prob, "dropped")):
                if not prob:
                    continue
                i = _next_hit(rng, prob, -1)
                hits = []
                while i < len(body):
                    hits.append(i)
                    i = _next_hit(rng, prob, i)
                if not hits:
                    continue
                damaged = True
                self.counts[kind] += len(hits)
                if kind == "flipped":
                    for i in hits:
                        body[i] ^= rng.randint(1, 255)
                else:
                    for i in reversed(hits):
                        del body[i]
            out += body
        else:
            out += frame
        if damaged:
            self.counts["damaged_frames"] += 1
        return bytes(out)


def _next_hit(rng: random.Random, p: float, i: int) -> int:
    if p >= 1.0:
        return i + 1
    u = rng.random()
    return i + 1 + int(math.log(1.0 - u) / math.log(1.0 - p))
