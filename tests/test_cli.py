"""The rosdrill CLI: the default experiment, and its answers to bad input."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def rosdrill(*args: str, cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """The CLI in a subprocess; ``env``: variables set on top of this process's environment."""
    return subprocess.run(
        [sys.executable, "-m", "rosdrill", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, **env} if env else None,
    )


def test_simulate_with_no_arguments_runs_the_ros_drill_case(tmp_path: Path) -> None:
    res = rosdrill("simulate", "--summary-json", "summary.json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "A_enc" in res.stdout and "stroke A12" in res.stdout and "offset angle" in res.stdout
    names = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert names == ["run.csv", "run.edges.csv", "run.json", "run.rrd"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["a_enc_counts"] == 4
    assert summary["counts_range"] == [-2, 2]
    assert 0.27 < summary["a12_deg"] < 0.45  # (3 Delta, 5 Delta), eq. (6)
    side = json.loads((tmp_path / "runs" / "run.json").read_text())
    want = {"kind": "sine", "amplitude_deg": 0.2, "frequency_hz": 500.0}
    assert side["metadata"]["config"]["reference"] == want


BAD_CONFIGS = {
    "unknown key": ("[loop]\nrate = 3\n", "loop.rate"),
    "unknown section": ("[plnt]\nx = 1\n", "plnt"),
    "non-positive resolution": ("[encoder]\ncounts_per_rev = 0\n", "encoder.counts_per_rev"),
    "negative resolution": ("[encoder]\ncounts_per_rev = -4000\n", "encoder.counts_per_rev"),
    "non-positive rate": ("[loop]\ncontrol_rate_hz = 0.0\n", "loop.control_rate_hz"),
    "offset at resolution": ("[encoder]\noffset_angle_deg = 0.09\n", "encoder.offset_angle_deg"),
    "offset negative": ("[encoder]\noffset_angle_deg = -0.01\n", "encoder.offset_angle_deg"),
    "period not a multiple": ("[loop]\ncontrol_rate_hz = 30000.0\n", "loop.control_rate_hz"),
    "model does not compile": ('[plant]\nmodel = "broken.xml"\n', "plant.model"),
    "model missing": ('[plant]\nmodel = "nowhere.xml"\n', "plant.model"),
    "unknown controller": ('[controller]\nname = "lqg"\n', "controller.name"),
    "bad controller param": ("[controller.params]\nkp = 1.0\n", "controller.params.kp"),
    "not toml": ("[loop\n", "--config"),
    "model missing, at another step": (
        '[plant]\nmodel = "nowhere.xml"\nphysics_step_s = 5e-6\n',
        "plant.model",
    ),
    "model broken, at another step": (
        '[plant]\nmodel = "broken.xml"\nphysics_step_s = 5e-6\n',
        "plant.model",
    ),
    "physics step zero": ("[plant]\nphysics_step_s = 0.0\n", "plant.physics_step_s"),
    "physics step coarse": ("[plant]\nphysics_step_s = 1e-4\n", "plant.physics_step_s"),
    "physics step not dividing": ("[plant]\nphysics_step_s = 3e-5\n", "plant.physics_step_s"),
    "physics step not a number": ('[plant]\nphysics_step_s = "fine"\n', "plant.physics_step_s"),
}


@pytest.mark.parametrize("case", sorted(BAD_CONFIGS))
def test_bad_config_gets_one_line_exit_2_and_no_output(tmp_path: Path, case: str) -> None:
    text, field = BAD_CONFIGS[case]
    (tmp_path / "broken.xml").write_text(
        "<mujoco><worldbody><body><joint type='hinge'/></body></wrldbody></mujoco>"
    )
    (tmp_path / "bad.toml").write_text(text)
    res = rosdrill("simulate", "--config", "bad.toml", "--out", "out", cwd=tmp_path)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert field in lines[0] and "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


@pytest.mark.parametrize("out", ["file.txt/sub", "/proc/rosdrill-out"])
def test_unwritable_output_path_is_refused(tmp_path: Path, out: str) -> None:
    (tmp_path / "file.txt").write_text("x")
    res = rosdrill("simulate", "--out", out, "--rerun", "none", cwd=tmp_path)
    assert res.returncode == 2
    assert "--out" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.stderr


def test_bad_flags_get_one_line_and_exit_2(tmp_path: Path) -> None:
    for args in (
        ["simulate", "--seed", "-1"],
        ["simulate", "--rerun", "show"],
        ["simulate", "--bogus"],
        ["simulate", "--physics-step-s", "7e-6"],
        ["simulate", "--physics-step-s", "fine"],
    ):
        res = rosdrill(*args, cwd=tmp_path)
        assert res.returncode == 2, args
        assert len(res.stderr.strip().splitlines()) == 1, res.stderr
        assert "Traceback" not in res.stderr


def test_failed_run_loses_nothing_already_written(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "ok.toml").write_text("[loop]\nduration_s = 0.01\n")
    assert rosdrill("simulate", "--config", "ok.toml", "--out", "out", cwd=tmp_path).returncode == 0
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in out.iterdir()}
    (tmp_path / "bad.toml").write_text("[loop]\nduration_s = 0.01\ncontrol_rate_hz = 30000.0\n")
    assert rosdrill("simulate", "--config", "bad.toml", "--out", "out", cwd=tmp_path).returncode == 2
    after = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in out.iterdir()}
    assert after == before


def _tree(root: Path) -> dict[str, str]:
    """Every file under root with its content hash: to prove nothing changed."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (("simulate", "--summary-json", "nowhere/s.json"), "--summary-json"),
        (("simulate", "--summary-json", "runs"), "--summary-json"),
        (("simulate", "--rerun", "save:runs"), "--rerun"),
        (("simulate", "--rerun", "save:nowhere/deeper/x.rrd"), "--rerun"),
        (("montecarlo", "--trials", "1", "--json", "."), "--json"),
        (("descriptors", "runs/run.csv", "--json", "runs"), "--json"),
        (("simulate", "--config", "short.toml"), "loop.duration_s"),
    ],
)
def test_output_paths_and_short_runs_are_refused_before_any_work(
    tmp_path: Path, args: tuple[str, ...], field: str
) -> None:
    """One line naming the flag, exit 2, the earlier run byte-identical, nothing created."""
    assert rosdrill("simulate", "--rerun", "none", cwd=tmp_path).returncode == 0
    (tmp_path / "short.toml").write_text("[loop]\nduration_s = 0.001\n")
    before = _tree(tmp_path)
    res = rosdrill(*args, cwd=tmp_path)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"rosdrill: error: {field}: must be"), res.stderr
    assert "Traceback" not in res.stderr
    assert _tree(tmp_path) == before
    assert not (tmp_path / "nowhere").exists()


def test_version_is_printed(tmp_path: Path) -> None:
    res = rosdrill("--version", cwd=tmp_path)
    assert res.returncode == 0 and res.stdout.startswith("rosdrill ")


def _signal_state(pid: int) -> str:
    """The process's blocked, ignored and caught signal masks (Linux), for a failure's
    message: a SIGTERM blocked or ignored from the parent would let the run finish."""
    try:
        lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    except OSError:
        return "no /proc status"
    return " ".join(line for line in lines if line.startswith(("SigBlk", "SigIgn", "SigCgt")))


@pytest.mark.parametrize("blocked_by_parent", [False, True])
def test_sigterm_during_simulate_leaves_no_partial_file(tmp_path: Path, blocked_by_parent: bool) -> None:
    """SIGTERM mid-run: exit 128 + 15, no traceback, nothing left. Also where the parent
    started rosdrill with SIGTERM blocked (a blocked mask is inherited; the CLI unblocks
    it, else the run went on to its end and exited 0)."""
    import signal
    import time

    def block() -> None:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})

    # 20 s simulated: the signal lands mid-run even on a loaded machine (a 5 s run once
    # ran to its end, exit 0, in a suite on two busy cores; not reproduced alone)
    (tmp_path / "long.toml").write_text("[loop]\nduration_s = 20.0\n")
    started = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "rosdrill", "simulate", "--config", "long.toml"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=block if blocked_by_parent else None,
    )
    deadline = started + 60
    while not list((tmp_path / "runs").glob(".*.partial")) and time.monotonic() < deadline:
        time.sleep(0.05)  # the recording has started
    seen = time.monotonic() - started
    state = _signal_state(proc.pid)
    assert proc.poll() is None, f"the run ended before the signal ({seen:.1f} s)"
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    took = time.monotonic() - started
    assert proc.returncode == 128 + signal.SIGTERM, (
        f"rc {proc.returncode}; recording seen at {seen:.1f} s, exit at {took:.1f} s; {state}; "
        f"stderr {err!r}; stdout tail {out[-300:]!r}"
    )
    assert "Traceback" not in err
    assert not (tmp_path / "runs").exists()  # made by this run, removed with what it held


_DROPPED_SIGTERM = """
import signal, sys, threading, weakref
import rosdrill.cli as cli
from rosdrill.sim.plant import Plant

def drop_a_sigterm():
    # SIGTERM handled inside a weakref callback, whose exception Python drops (reports as
    # unraisable): what the import machinery did to a real SIGTERM, made deterministic
    def callback(_ref):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})  # the handler runs here

    class Target:
        pass

    target = Target()
    ref = weakref.ref(target, callback)
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
    signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)  # pending on this thread
    del target
    print("survived the handler", file=sys.stdout, flush=True)

advance = Plant.advance
calls = [0]

def advance_then_drop(self, *args, **kwargs):
    calls[0] += 1
    if calls[0] == 200:
        drop_a_sigterm()
    return advance(self, *args, **kwargs)

Plant.advance = advance_then_drop
sys.exit(cli.main(["simulate", "--config", "run.toml"]))
"""


def test_a_sigterm_whose_exit_python_drops_still_stops_the_run(tmp_path: Path) -> None:
    """The handler's exit raised where Python discards it (a weakref callback here; the
    import lock's callback and a compiled module's ``abc.register`` in the runs that went
    on to exit 0): the loop raises it again. Exit 128 + 15, stderr empty, nothing left."""
    import signal

    (tmp_path / "run.toml").write_text("[loop]\nduration_s = 2.0\n")
    (tmp_path / "drop.py").write_text(_DROPPED_SIGTERM)
    res = subprocess.run(
        [sys.executable, "drop.py"], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert "survived the handler" in res.stdout, (res.stdout, res.stderr)  # the exit was dropped
    assert res.returncode == 128 + signal.SIGTERM, (res.returncode, res.stdout[-300:], res.stderr)
    assert res.stderr == ""
    assert not (tmp_path / "runs").exists()


def test_a_requested_stop_commits_nothing_and_keeps_what_was_there(tmp_path: Path) -> None:
    """`write_files_atomically` after a stop request: SystemExit(143), the old file whole,
    no temporary sibling left."""
    import signal

    from rosdrill.io import termination
    from rosdrill.io.record import write_files_atomically

    old = tmp_path / "run.csv"
    old.write_text("old\n")
    termination.request(signal.SIGTERM)
    try:
        with pytest.raises(SystemExit) as stopped:
            write_files_atomically({old: "new\n", tmp_path / "run.json": "{}\n"})
    finally:
        termination.clear()
    assert stopped.value.code == 128 + signal.SIGTERM
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv"]
    assert old.read_text() == "old\n"
    write_files_atomically({old: "new\n"})  # the request cleared: written
    assert old.read_text() == "new\n"


@pytest.mark.parametrize("value", ["0", "two", "-1"])
def test_a_bad_thread_cap_gets_one_line_exit_2_and_no_output(tmp_path: Path, value: str) -> None:
    """``ROSDRILL_THREADS`` (the threads a process steps MuJoCo in) is checked like a flag."""
    res = rosdrill(
        "simulate", "--rerun", "none", "--out", "out", cwd=tmp_path, env={"ROSDRILL_THREADS": value}
    )
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "ROSDRILL_THREADS" in lines[0] and ">= 1" in lines[0]
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
