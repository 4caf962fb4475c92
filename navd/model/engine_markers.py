"""JSON schemas of the engine-input markers (``/engine/advance``, ``/engine/dropped``).

The daemon writes them so that ``navd replay`` can call the Engine exactly as
the live loop did; replay ``--out`` writes them too.  They are part of the
recording contract, so they live in the model beside the message types.
"""

from __future__ import annotations

from typing import Any

ADVANCE_SCHEMA: dict[str, Any] = {
    "title": "navd.EngineAdvance",
    "type": "object",
    "properties": {"t": {"type": "number", "description": "Engine.advance_to argument [s, navd timeline]"}},
    "required": ["t"],
}
DROPPED_SCHEMA: dict[str, Any] = {
    "title": "navd.EngineDropped",
    "type": "object",
    "properties": {"seqs": {"type": "array", "items": {"type": "integer"},
                            "description": "sequence numbers of inputs the engine queue dropped"}},
    "required": ["seqs"],
}
