"""Physical constants and unit conversions used across navd (SI inside, degrees only at the edges)."""

from __future__ import annotations

import math

STANDARD_GRAVITY_MPS2 = 9.80665  # 1 g (CGPM 1901)
RAD_TO_DEG = 180.0 / math.pi
DEG_TO_RAD = math.pi / 180.0
