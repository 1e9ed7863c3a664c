"""experiments/blind_push.py on a tiny grid: structure only (which cells seat is what the script measures)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import blind_push  # noqa: E402

OFFSETS, DIRECTIONS = (0.0, 3.0), (0.0, 135.0)
KEYS = {"task", "offset_mm", "direction_deg", "applied_offset_mm", "seated", "final_error_mm", "deepest_mm"}


def test_blind_push_records_on_a_tiny_usb_grid():
    records = blind_push.measure("usb", OFFSETS, DIRECTIONS, push_seconds=0.5)
    assert [(r["offset_mm"], r["direction_deg"]) for r in records] == [(o, d) for o in OFFSETS for d in DIRECTIONS]
    for r in records:
        assert KEYS <= set(r), f"missing {KEYS - set(r)}"
        assert r["task"] == "usb" and isinstance(r["seated"], bool)
        assert abs(r["applied_offset_mm"] - r["offset_mm"]) < 0.1, r
        assert r["alignment_miss_mm"] < 0.1, r  # the offset vector, direction included, was applied
        assert math.isfinite(r["deepest_mm"]), r
    assert all(math.isfinite(r["final_error_mm"]) for r in records if r["offset_mm"] == 0.0)
    header, rows = blind_push.table(records)
    assert len(rows) == len(OFFSETS) and all(len(row) == len(header) == len(DIRECTIONS) + 4 for row in rows)
