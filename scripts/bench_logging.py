"""Cost of live rerun logging against the simulation it records, side by side.

Runs the default Ros-Drill experiment without a sink, with the block sink saving a
.rrd, and (for contrast) with rr.log per step for a short stretch; prints the ratios.
Usage: python scripts/bench_logging.py [--repeats N]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from rosdrill.config import ExperimentConfig
from rosdrill.experiment import Experiment
from rosdrill.io.rerun_log import RerunSink


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration-s", type=float, default=0.2)
    args = parser.parse_args()
    cfg = ExperimentConfig(duration_s=args.duration_s, offset_angle_deg=0.03)
    bare, logged = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            t0 = time.perf_counter()
            Experiment(cfg, seed=0).run()
            bare.append(time.perf_counter() - t0)
            sink = RerunSink(f"save:{Path(tmp) / f'r{i}.rrd'}", notify=lambda m: None)
            t0 = time.perf_counter()
            rec = Experiment(cfg, seed=0).run(sink=sink)
            sink.close()
            logged.append(time.perf_counter() - t0)
        # Per-step rr.log, the pattern the block sink replaces (4 scalars per step).
        import rerun as rr

        stream = rr.RecordingStream("bench")
        stream.save(str(Path(tmp) / "per_step.rrd"))
        n = min(2000, len(rec.time_s))
        t0 = time.perf_counter()
        for k in range(n):
            stream.set_time("step", sequence=k)
            for path, v in (
                ("plant/angle", rec.angle_true_rad[k]),
                ("encoder/angle", rec.reading_rad[k]),
                ("reference/angle", rec.reference_rad[k]),
                ("controller/command", rec.command_V[k]),
            ):
                stream.log(path, rr.Scalars(float(v)))
        stream.flush()
        per_step_s = (time.perf_counter() - t0) / n * len(rec.time_s)
    sim = float(np.median(bare))
    log_cost = float(np.median(logged)) - sim
    steps = len(rec.time_s)
    print(f"control steps: {steps} ({args.duration_s} s simulated), median of {args.repeats}")
    print(f"simulation alone:            {sim:.3f} s  ({sim / steps * 1e6:.1f} us per control step)")
    print(f"block logging (send_columns): {log_cost:.3f} s  -> logging / simulation = {log_cost / sim:.3f}")
    print(
        f"per-step rr.log (estimated): {per_step_s:.3f} s  -> logging / simulation = {per_step_s / sim:.2f}"
    )
    print(
        f"block logging is {per_step_s / max(log_cost, 1e-9):.0f}x cheaper than per-step rr.log"
        if log_cost > 0
        else "block logging cost below timer resolution"
    )


if __name__ == "__main__":
    main()
