"""Run file round trip and validation, the rerun recording, plug-in controllers."""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rosdrill.config import ExperimentConfig
from rosdrill.experiment import Experiment
from rosdrill.io.errors import InputError
from rosdrill.io.record import check_edges_against_counts, load_run, quantise_edges
from rosdrill.io.rerun_log import RerunSink
from rosdrill.sim.control import available, make_controller
from rosdrill.sim.encoder import check_record


@pytest.fixture(scope="module")
def short_run():  # type: ignore[no-untyped-def]
    return Experiment(ExperimentConfig(duration_s=0.02), seed=3).run()


def test_run_file_round_trips_exactly(tmp_path: Path, short_run) -> None:  # type: ignore[no-untyped-def]
    paths = short_run.save(tmp_path / "r")
    assert sorted(p.name for p in paths) == ["r.csv", "r.edges.csv", "r.json"]
    back = load_run(tmp_path / "r.csv")
    for name, value in short_run.channels().items():
        np.testing.assert_array_equal(getattr(back, name), value, err_msg=name)
    assert back.edges is not None and short_run.edges is not None
    np.testing.assert_array_equal(back.edges.time_s, short_run.edges.time_s)
    side = json.loads((tmp_path / "r.json").read_text())
    assert side["format"] == "rosdrill-run/1"
    assert side["counts_per_rev"] == 4000
    assert side["offset_angle_rad"] == short_run.offset_angle_rad
    for key in ("inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm"):
        assert key in side["model"]
    assert side["metadata"]["seed"] == 3 and "mujoco" in side["metadata"]["versions"]
    header = (tmp_path / "r.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["time_s", "command_V", "encoder_counts"]


def _write(tmp_path: Path, csv: str, side: dict) -> Path:  # type: ignore[type-arg]
    (tmp_path / "x.csv").write_text(csv)
    (tmp_path / "x.json").write_text(json.dumps(side))
    return tmp_path / "x.csv"


SIDE = {
    "format": "rosdrill-run/1",
    "counts_per_rev": 4000,
    "torque_per_volt_Nm_per_V": 0.01,
    "description": "t",
}


@pytest.mark.parametrize(
    ("csv", "side", "match"),
    [
        ("time_s,command_V\n0,0\n1,0\n", SIDE, "column encoder_counts"),
        ("time_s,command_V,encoder_counts\n0,0,0\n1,0,0\n3,0,0\n", SIDE, "uniformly sampled"),
        ("time_s,command_V,encoder_counts\n0,nan,0\n1,0,0\n", SIDE, "NaN"),
        ("time_s,command_V,encoder_counts\n0,0,0\n1,0,2\n", SIDE, "at most one count"),
        ("time_s,command_V,encoder_counts\n0,0,0\n1,0,1\n", {**SIDE, "counts_per_rev": 0}, "counts_per_rev"),
        (
            "time_s,command_V,encoder_counts\n0,0,0\n1,0,1\n",
            {k: v for k, v in SIDE.items() if k != "format"},
            "format",
        ),
    ],
)
def test_bad_run_files_are_refused_with_the_problem_named(
    tmp_path: Path, csv: str, side: dict, match: str
) -> None:  # type: ignore[type-arg]
    with pytest.raises(InputError, match=match):
        load_run(_write(tmp_path, csv, side))


def test_a_sidecar_that_disagrees_with_the_counts_is_refused_by_the_encoder(tmp_path: Path) -> None:
    csv = "time_s,command_V,encoder_counts,angle_true_rad\n0,0,0,0\n1,0,1,0\n2,0,1,0\n"
    rec = load_run(_write(tmp_path, csv, {**SIDE, "offset_angle_rad": 1e-4}))
    with pytest.raises(InputError, match="x.json: must be consistent.*disagree"):
        check_record(rec, "x.json")


def test_a_foreign_run_file_loads(tmp_path: Path) -> None:
    """A bench's file: required columns only, another rate, integer-valued counts."""
    t = np.arange(100) / 5000.0
    counts = np.round(2 * np.sin(2 * math.pi * 500 * t)).astype(int)
    rows = "\n".join(f"{a:.6f},{0.1:.3f},{c}" for a, c in zip(t, counts, strict=True))
    rec = load_run(_write(tmp_path, "time_s,command_V,encoder_counts\n" + rows + "\n", SIDE))
    assert rec.sample_period_s == pytest.approx(2e-4)
    assert rec.angle_true_rad is None and rec.edges is None
    np.testing.assert_array_equal(rec.encoder_counts, counts)


def test_recording_reads_back_with_the_logged_values(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    path = tmp_path / "rec.rrd"
    sink = RerunSink(f"save:{path}", notify=lambda m: None)
    rec = Experiment(ExperimentConfig(duration_s=0.03), seed=5).run(sink=sink)
    assert not path.exists()  # written under a temporary name until closed
    sink.close()
    got: dict[str, list[np.ndarray]] = {}
    steps: dict[str, list[np.ndarray]] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names:
            continue
        values = np.concatenate(
            [np.asarray(v, dtype=float) for v in batch.column("Scalars:scalars").to_pylist()]
        )
        got.setdefault(chunk.entity_path, []).append(values)
        if "step" in batch.schema.names:
            steps.setdefault(chunk.entity_path, []).append(np.asarray(batch.column("step").to_pylist()))
    deg = 180 / math.pi
    expected = {
        "/plant/angle": rec.angle_true_rad * deg,
        "/encoder/angle": rec.reading_rad * deg,
        "/reference/angle": rec.reference_rad * deg,
        "/controller/command": rec.command_V,
    }
    for entity, values in expected.items():
        np.testing.assert_array_equal(np.concatenate(got[entity]), values, err_msg=entity)
        np.testing.assert_array_equal(np.concatenate(steps[entity]), np.arange(len(values)))
    assert rec.edges is not None
    np.testing.assert_allclose(
        np.concatenate(got["/encoder/edges"]), rec.edges.counts_after * 0.09, rtol=1e-12
    )


def test_edge_points_sit_on_the_true_curve_at_k_delta_minus_a(tmp_path: Path) -> None:
    """With the offset angle given, each edge point is where the edge happens: the true
    angle passes through it inside the edge's sample interval (the offset angle shows)."""
    from rerun.chunk import RrdReader

    from rosdrill.io.rerun_log import ViewWindow, run_info

    path = tmp_path / "rec.rrd"
    exp = Experiment(ExperimentConfig(duration_s=0.03), seed=5)
    a = float(exp.encoder.offset_angle_rad)
    delta = exp.encoder.resolution_rad
    sink = RerunSink(
        f"save:{path}", offset_angle_rad=a, window=ViewWindow(0.03, 500.0), notify=lambda m: None
    )
    sink.log_run_info(run_info(exp.config, exp.encoder, exp.seed))
    rec = exp.run(sink=sink)
    sink.log_cycles(exp.cycles(rec), desired_a12_rad=math.radians(0.4))
    sink.close()
    values: dict[str, list[float]] = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names:
            for v in batch.column("Scalars:scalars").to_pylist():
                values.setdefault(str(chunk.entity_path), []).extend(v)
        values.setdefault(str(chunk.entity_path), [])
    assert rec.edges is not None and rec.angle_true_rad is not None
    edge_deg = np.array(values["/encoder/edges"])
    e = rec.edges
    level = (e.counts_after + (e.direction < 0)) * delta - a  # k delta - a
    np.testing.assert_allclose(edge_deg, np.degrees(level), rtol=0, atol=1e-12)
    period = rec.sample_period_s
    k = np.floor(e.time_s / period).astype(int)
    lo = np.minimum(
        rec.angle_true_rad[k], rec.angle_true_rad[np.minimum(k + 1, len(k) and len(rec.time_s) - 1)]
    )
    hi = np.maximum(rec.angle_true_rad[k], rec.angle_true_rad[np.minimum(k + 1, len(rec.time_s) - 1)])
    inside = (level >= lo - 1e-9) & (level <= hi + 1e-9)
    assert inside.mean() > 0.95  # (near a turn the curve can pass a level and come back)
    n_cycles = len(exp.cycles(rec))
    assert len(values["/cycles/stroke/true"]) == n_cycles
    assert len(values["/cycles/bias/ideal"]) == n_cycles
    assert "/run" in values


def test_spawn_without_display_saves_instead_without_stalling(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    messages: list[str] = []
    t0 = time.perf_counter()
    sink = RerunSink("spawn", fallback_path=tmp_path / "f.rrd", notify=messages.append)
    assert time.perf_counter() - t0 < 2.0
    assert sink.kind == "save" and "no display" in messages[0]
    sink.close()
    assert (tmp_path / "f.rrd").stat().st_size > 0


@pytest.mark.parametrize("mode", ["save:", "serve:0", "serve:x", "view", ""])
def test_bad_rerun_mode_is_refused(mode: str) -> None:
    with pytest.raises(InputError, match="--rerun"):
        RerunSink(mode)


def test_a_controller_from_outside_the_project_plugs_in(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An installed distribution declaring the entry point is found by name."""
    pkg = tmp_path / "site"
    (pkg / "outside_law").mkdir(parents=True)
    (pkg / "outside_law" / "__init__.py").write_text(
        "class Bang:\n"
        "    def __init__(self, level_V=1.0):\n        self.level_V = level_V\n"
        "    def reset(self, context):\n        pass\n"
        "    def step(self, time_s, measured_angle_rad, reference_rad, edges):\n"
        "        return self.level_V if reference_rad > measured_angle_rad else -self.level_V\n"
    )
    dist = pkg / "outside_law-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: outside-law\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[rosdrill.controllers]\nbang = outside_law:Bang\n")
    monkeypatch.syspath_prepend(str(pkg))
    assert "bang" in available()
    cfg = ExperimentConfig(duration_s=0.01, controller="bang", controller_params={"level_V": 2.0})
    rec = Experiment(cfg, seed=0).run()
    assert set(np.unique(rec.command_V)) <= {-2.0, 2.0}
    with pytest.raises(InputError, match="controller.params.gain"):
        make_controller("bang", gain=1.0)


def test_serve_mode_serves_over_grpc_on_a_loopback_port() -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    messages: list[str] = []
    sink = RerunSink(f"serve:{port}", notify=messages.append)
    assert sink.kind == "serve" and sink.url is not None and str(port) in sink.url
    assert "rerun --connect" in messages[0]
    Experiment(ExperimentConfig(duration_s=0.005), seed=0).run(sink=sink)
    sink.close()


def test_an_edge_after_the_last_sample_stays_after_it_on_the_capture_timer(
    short_run,  # type: ignore[no-untyped-def]
) -> None:
    """An edge in the last sample period, within a tick of the run's end, is latched at
    the run's end, not on the last sample (which read the count before it). On
    `encoder_heldout26`'s `stribeck_friction-1` the timer put such an edge on the last
    sample, and calibrate refused the run the testbed had written."""
    import copy

    from rosdrill.io.record import EdgeEvents

    rec = copy.deepcopy(short_run)
    grid = rec.time_s
    period = float(grid[1] - grid[0])
    last = int(rec.encoder_counts[-1])
    before = rec.edges
    late = [grid[-1] + 0.25 * period, grid[-1] + period - 0.4e-6]  # up, then down again
    rec.edges = EdgeEvents(
        np.concatenate([before.time_s, late]),
        np.concatenate([before.counts_after, [last + 1, last]]).astype(np.int64),
        np.concatenate([before.direction, [1, -1]]).astype(np.int64),
    )
    check_edges_against_counts(rec, "r")  # exact times: after the last sample
    inside = before.time_s.copy()
    quantise_edges(rec, 1e-6)
    t = rec.edges.time_s
    assert t[-2] == pytest.approx(grid[-1] + 0.25 * period + 0.5e-6, abs=1e-12)  # the tick at or after
    assert t[-1] == grid[-1] + period  # the tick reaches the next sample's time: the run's end
    ticks = (t[:-2] - inside) / 1e-6
    assert np.all((ticks >= -1e-6) & (ticks < 1 + 1e-6))  # the others: at most a tick later
    check_edges_against_counts(rec, "r")  # and the samples still read them


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(
    n=st.integers(2, 40),
    ticks_per_period=st.sampled_from([1, 2, 5, 50]),
    raw=st.lists(st.floats(0.0, 1.0, exclude_max=True), min_size=1, max_size=60),
    ups=st.lists(st.booleans(), min_size=60, max_size=60),
)
def test_the_capture_timer_latches_each_edge_at_its_first_tick_and_the_samples_still_read_them(
    n: int, ticks_per_period: int, raw: list[float], ups: list[bool]
) -> None:
    """Against an exact reference: edges anywhere in the run, up to its end (the last
    sample plus a period), some exactly on a tick or a sample. Each latched time is the
    first tick at or after the edge (a sample's time where the tick reaches it, the run's
    end after the last sample), the order is kept, and every sample reads the count the
    exact edge times give it."""
    from rosdrill.io.record import EdgeEvents, RunRecord

    period = 5e-5
    res = period / ticks_per_period
    grid = np.arange(n) * period
    end = n * period
    # edge times on an integer grid of 1/4 tick, so "on a tick" and "on a sample" occur
    quarter = res / 4
    t = np.sort(np.round(np.asarray(raw) * end / quarter) * quarter)
    t = t[t > 0]
    if not t.size:
        return
    direction = np.where(np.asarray(ups[: t.size]), 1, -1).astype(np.int64)
    after = np.cumsum(direction)
    idx = np.searchsorted(t, grid, side="right") - 1  # the exact reading of each sample
    counts = np.where(idx >= 0, after[np.maximum(idx, 0)], 0).astype(np.int64)
    rec = RunRecord(
        time_s=grid,
        command_V=np.zeros(n),
        encoder_counts=counts,
        counts_per_rev=4000,
        torque_per_volt_Nm_per_V=0.012,
        edges=EdgeEvents(t.copy(), after.copy(), direction.copy()),
    )
    check_edges_against_counts(rec, "r")
    quantise_edges(rec, res)
    got = rec.edges.time_s
    want = np.ceil(t / res - 1e-9) * res  # the first tick at or after (ticks from 0)
    assert np.allclose(got, want, rtol=0, atol=1e-12)
    assert np.all(got >= t - 1e-12) and np.all(got <= end + 1e-12)
    assert np.all(np.diff(got) >= 0)
    check_edges_against_counts(rec, "r")
