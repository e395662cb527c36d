"""SIGTERM sent to ``rosdrill simulate`` just after its recording starts, many times.

Each run is a 20 s simulation (``[loop] duration_s = 20``) in a fresh directory. The
script waits for the hidden partial recording to appear, sleeps a random time in
``[0, --delay-max-s]`` (seeded), sends SIGTERM and counts the runs that did not end as
asked: exit status 128 + 15, nothing on stderr, no ``runs/`` left behind. With
``--load N`` it keeps N busy-looping processes beside it (the suite's two xdist workers
on two cores), which is where a dropped exit was seen: the handler ran inside code that
C calls and whose errors C drops (the import lock's weakref callback, ``abc.register``
from pandas' compiled import), and the run went on to its end and exited 0.

Usage:
    python scripts/sigterm_stress.py --runs 140 --load 2 --seed 4
"""

from __future__ import annotations

import argparse
import multiprocessing
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _busy() -> None:  # pragma: no cover - a load generator
    while True:
        pass


def _count(text: str, lo: int) -> int:
    value = int(text)
    if value < lo:
        raise argparse.ArgumentTypeError(f"must be an integer >= {lo}, got {text}")
    return value


def _seconds(text: str) -> float:
    value = float(text)
    if not 0 <= value <= 5:
        raise argparse.ArgumentTypeError(f"must be in [0, 5] s, got {text}")
    return value


def one_run(rng: random.Random, delay_max_s: float) -> tuple[bool, str]:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "long.toml").write_text("[loop]\nduration_s = 20.0\n")
        started = time.monotonic()
        proc = subprocess.Popen(
            [sys.executable, "-m", "rosdrill", "simulate", "--config", "long.toml"],
            cwd=d,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        while not list((d / "runs").glob(".*.partial")) and time.monotonic() - started < 60:
            time.sleep(0.002)
        seen = time.monotonic() - started
        delay = rng.uniform(0.0, delay_max_s)
        time.sleep(delay)
        if proc.poll() is not None:
            return False, f"ended before the signal (rc {proc.returncode}, {seen:.1f} s)"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=200)
        took = time.monotonic() - started
        left = (d / "runs").exists()
        ok = proc.returncode == 128 + signal.SIGTERM and not err and not left
        why = f"rc {proc.returncode}, seen {seen:.2f} s, delay {delay:.3f} s, exit {took:.1f} s"
        if left:
            why += ", runs/ left"
        if err:
            why += f", stderr {err[-300:]!r}"
        return ok, why


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=lambda s: _count(s, 1), default=60, help="runs (>= 1)")
    ap.add_argument("--load", type=lambda s: _count(s, 0), default=2, help="busy processes beside (>= 0)")
    ap.add_argument("--delay-max-s", type=_seconds, default=0.05, help="signal delay range, s, in [0, 5]")
    ap.add_argument("--seed", type=int, default=4, help="seed of the delays")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    hogs = [multiprocessing.Process(target=_busy, daemon=True) for _ in range(args.load)]
    for h in hogs:
        h.start()
    bad = 0
    t0 = time.monotonic()
    try:
        for k in range(args.runs):
            ok, why = one_run(rng, args.delay_max_s)
            bad += not ok
            if not ok:
                print(f"run {k}: {why}", flush=True)
    finally:
        for h in hogs:
            h.terminate()
    print(
        f"{bad} of {args.runs} runs did not end as asked (exit 143, stderr empty, nothing left); "
        f"load {args.load}, delays in [0, {args.delay_max_s}] s, seed {args.seed}, "
        f"{time.monotonic() - t0:.0f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
