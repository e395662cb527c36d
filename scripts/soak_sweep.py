"""Soak check: a sweep killed with SIGKILL at random moments, resumed each time.

    python scripts/soak_sweep.py                      # the 10,000-run offset sweep, 5 kills
    python scripts/soak_sweep.py --kills 5 --seed 0 --out soak-10k --json soak.json

Each round starts ``rosdrill sweep SPEC --out DIR`` in a session of its own, waits a
random time (seeded), and sends SIGKILL to the sweep process only, never to its
workers: they must exit by themselves (``rosdrill.scale.workers``). After each kill the
script lists every process still in that session. After the last kill the sweep is
resumed to the end. The checks, each printed as a figure:

- processes left behind after each kill (must be 0 within 5 s);
- rows in ``results.parquet`` against the design: none lost, none duplicated;
- no ``.partial`` file left anywhere under DIR;
- ``--check-tasks`` tasks, drawn at random, recomputed in this process from the design
  and compared with the resumed sweep's rows, column by column (must be identical).

Exit status 0 when every check passes, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SPEC = ROOT / "scripts" / "sweeps" / "offset_10k.toml"


def session_processes(sid: int) -> list[int]:
    """Live (non-zombie) processes whose session id is ``sid``."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                stat = fh.read()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
        state, session = fields[0], int(fields[3])
        if session == sid and state != "Z":
            pids.append(int(entry))
    return pids


def sweep_command(spec: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "rosdrill.cli", "sweep", str(spec), "--out", str(out), "--no-progress"]


def one_kill(spec: Path, out: Path, delay_s: float) -> dict[str, object]:
    """Start the sweep, SIGKILL its main process after delay_s, count what is left behind."""
    proc = subprocess.Popen(
        sweep_command(spec, out), start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    t0 = time.monotonic()
    try:
        proc.wait(timeout=delay_s)
        finished = True
    except subprocess.TimeoutExpired:
        finished = False
    parts_before = len(list((out / "parts").glob("part-*.parquet"))) if (out / "parts").exists() else 0
    left_at_kill = session_processes(proc.pid)
    if not finished:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    deadline = time.monotonic() + 5.0
    left = session_processes(proc.pid)
    while left and time.monotonic() < deadline:
        time.sleep(0.05)
        left = session_processes(proc.pid)
    if left:  # clean up for the next round, but report it
        for pid in left:
            os.kill(pid, signal.SIGKILL)
    return {
        "delay_s": round(delay_s, 2),
        "killed": not finished,
        "ran_s": round(time.monotonic() - t0, 2),
        "processes_in_session_at_kill": len(left_at_kill),
        "processes_left_after_5_s": len(left),
        "parts_done_at_kill": parts_before,
    }


def recompute(spec_path: Path, task_ids: list[int]) -> dict[int, list[dict[str, object]]]:
    from rosdrill.scale.sweep import expand_design, load_sweep, make_tasks, run_task

    spec = load_sweep(spec_path)
    tasks = make_tasks(expand_design(spec), spec.batch_size)
    return {i: run_task(tasks[i], spec.duration_s, spec.judge_cycles, 1, spec.seed) for i in task_ids}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--spec", type=Path, default=DEFAULT_SPEC)
    p.add_argument("--out", type=Path, default=Path("soak-sweep"))
    p.add_argument("--kills", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--min-delay-s", type=float, default=0.5)
    p.add_argument("--max-delay-s", type=float, default=60.0)
    p.add_argument("--check-tasks", type=int, default=2)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)

    import pandas as pd

    if args.out.exists():
        shutil.rmtree(args.out)
    rng = np.random.default_rng(args.seed)
    t_start = time.monotonic()
    rounds = []
    for k in range(args.kills):
        delay = float(rng.uniform(args.min_delay_s, args.max_delay_s))
        r = one_kill(args.spec, args.out, delay)
        rounds.append(r)
        print(f"kill {k + 1}: {json.dumps(r)}", flush=True)
    final = subprocess.run(sweep_command(args.spec, args.out), capture_output=True, text=True)
    wall_s = time.monotonic() - t_start
    print(f"resume to the end: exit {final.returncode}; {final.stdout.strip()}", flush=True)

    design = pd.read_parquet(args.out / "design.parquet")
    results = pd.read_parquet(args.out / "results.parquet")
    manifest = json.loads((args.out / "sweep.json").read_text())
    ids = results["run_id"].to_numpy()
    expected = design["run_id"].to_numpy()
    partials = [str(p.relative_to(args.out)) for p in args.out.rglob("*.partial")]
    n_tasks = int(manifest["tasks"])
    draw = rng.choice(n_tasks, size=min(args.check_tasks, n_tasks), replace=False)
    check_ids = sorted(int(i) for i in draw)
    mismatched: list[str] = []
    for i, rows in recompute(args.spec, check_ids).items():
        fresh = pd.DataFrame(rows).set_index("run_id").sort_index()
        got = results.set_index("run_id").loc[fresh.index, fresh.columns]
        for col in fresh.columns:
            a, b = fresh[col].to_numpy(), got[col].to_numpy()
            same = np.array_equal(a, b, equal_nan=True) if a.dtype.kind == "f" else bool((a == b).all())
            if not same:
                mismatched.append(f"task {i}: {col}")
    summary = {
        "spec": str(args.spec),
        "runs_in_design": int(len(expected)),
        "rows_in_results": int(len(ids)),
        "rows_lost": int(len(np.setdiff1d(expected, ids))),
        "rows_duplicated": int(len(ids) - len(np.unique(ids))),
        "kills": sum(bool(r["killed"]) for r in rounds),
        "processes_left_behind": sum(int(r["processes_left_after_5_s"]) for r in rounds),
        "partial_files_left": partials,
        "tasks_recomputed": check_ids,
        "recomputed_columns_differing": mismatched,
        "final_exit": final.returncode,
        "wall_s_all_rounds": round(wall_s, 1),
        "rounds": rounds,
    }
    ok = (
        final.returncode == 0
        and summary["rows_lost"] == 0
        and summary["rows_duplicated"] == 0
        and summary["rows_in_results"] == summary["runs_in_design"]
        and summary["processes_left_behind"] == 0
        and not partials
        and not mismatched
    )
    summary["passed"] = ok
    text = json.dumps(summary, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
