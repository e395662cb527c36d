"""Regenerate the golden trajectories of tests/test_golden.py (the only way to change them).

Usage: python scripts/regen_golden.py

Each golden case is a seeded run through the public blocks; the file keeps the
channels, the edge events and the versions that made them (MuJoCo above all: a
different MuJoCo may move the last bits, and the test says which version wrote the
file it compares against).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.golden_cases import ALL_CASES, golden_path, run_case  # noqa: E402


def main() -> int:
    for name in ALL_CASES:
        rec = run_case(name)
        edges = rec.edges
        path = golden_path(name)
        np.savez_compressed(
            path,
            time_s=rec.time_s,
            angle_true_rad=rec.angle_true_rad,
            encoder_counts=rec.encoder_counts,
            command_V=rec.command_V,
            reference_rad=rec.reference_rad,
            **(
                {}
                if edges is None
                else {
                    "edge_time_s": edges.time_s,
                    "edge_counts_after": edges.counts_after,
                    "edge_direction": edges.direction,
                }
            ),
        )
        meta = {"case": name, "versions": rec.metadata.get("versions", {})}
        path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
        print(f"wrote {path} ({len(rec.time_s)} samples, {0 if edges is None else len(edges)} edges)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
