"""Property-based fuzzing of the CLI's inputs (issue 10).

Every example runs a subcommand in-process on generated input: configs, run files
(CSV bytes, sidecar JSON, edges), sweep files, output paths. Each asserts:

- the exit status is 0 or 2, and no exception escapes (no traceback);
- exit 2: at most one line on stderr, and nothing under the working directory changed;
- exit 0: nothing but the command's own outputs appeared (no stray files).

The examples are derandomized, so CI runs the same ones every time.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from rosdrill.cli import main

FUZZ = settings(
    max_examples=100,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _tree(root: Path) -> dict[str, str]:
    """Every file (by content hash) and every directory under root."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
        for p in sorted(root.rglob("*"))
    }


def _run(args: list[str], cwd: Path) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(args)
            except SystemExit as exc:  # argparse's own exits (bad flags: 2)
                code = int(exc.code or 0)
    finally:
        os.chdir(old)
    return code, err.getvalue()


def _check(args: list[str], setup: Callable[[Path], None], allowed_new: Callable[[str], bool]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        setup(root)
        before = _tree(root)
        code, err = _run(args, root)
        assert code in (0, 2), (args, code, err)
        assert "Traceback" not in err, err
        after = _tree(root)
        if code == 2:
            assert len(err.strip().splitlines()) <= 1, err
            assert after == before, sorted(set(after) ^ set(before))
        else:
            new = [p for p in after if p not in before or after[p] != before[p]]
            files = [p for p in new if after[p] != "dir" and allowed_new(p)]
            stray = [
                p
                for p in new
                if not (allowed_new(p) if after[p] != "dir" else any(f.startswith(p + "/") for f in files))
            ]
            assert not stray, stray
        assert not [p for p in after if ".partial" in p or p.endswith(".tmp")], after


# -- values a TOML file may hold -------------------------------------------------------
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f'"{k}" = {_toml_value(x)}' for k, x in v.items()) + "}"
    return json.dumps(str(v))


def _toml(tables: dict[str, dict[str, Any]]) -> str:
    lines = []
    for section, table in tables.items():
        lines.append(f"[{section}]")
        lines += [f'"{k}" = {_toml_value(v)}' for k, v in table.items()]
    return "\n".join(lines) + "\n"


SCALARS = st.one_of(
    st.integers(-5, 5000),
    st.sampled_from([0.0, -1.0, 1e-9, 0.01, 0.2, 500.0, 2e4, 1e12, math.inf, -math.inf, math.nan]),
    st.booleans(),
    st.sampled_from(["", "pid", "x", "0.2", "dwell-amplitude"]),
    st.lists(st.integers(-2, 2), max_size=3),
)

CONFIG_KEYS = {
    "run": ["seed", "description", "bogus"],
    "reference": ["amplitude_deg", "frequency_hz"],
    "encoder": ["counts_per_rev", "offset_angle_deg", "quantizer"],
    "loop": ["control_rate_hz"],
    "plant": ["model", "inertia_kg_m2", "viscous_Nm_s_per_rad", "coulomb_Nm", "torque_per_volt_Nm_per_V"],
    "controller": ["name", "params"],
}


def _mostly(rnd: Any, valid: Any, invalid: list[Any]) -> Any:
    """The valid value seven times in eight, else one of the invalid ones."""
    return valid if rnd.random() < 7 / 8 else rnd.choice(invalid)


@st.composite
def configs(draw: st.DrawFn) -> str:
    tables: dict[str, dict[str, Any]] = {}
    sections = draw(st.lists(st.sampled_from(sorted(CONFIG_KEYS)), max_size=3, unique=True))
    if draw(st.integers(0, 9)) == 0:
        sections.append("nonsense")
    for section in sections:
        keys = draw(st.lists(st.sampled_from(CONFIG_KEYS.get(section, ["x"])), max_size=2, unique=True))
        table = {k: draw(SCALARS) for k in keys}
        if section == "controller" and "params" in table:
            table["params"] = draw(
                st.dictionaries(st.sampled_from(["kp_V_per_rad", "gain"]), SCALARS, max_size=2)
            )
        tables[section] = table
    rnd = draw(st.randoms(use_true_random=False))
    duration = _mostly(rnd, 0.02, [0.0, -1.0, 1e-9, math.inf, math.nan, "0.01"])
    tables.setdefault("loop", {})["duration_s"] = duration  # runs stay short
    return _toml(tables)


@FUZZ
@given(text=configs(), raw=st.one_of(st.none(), st.none(), st.none(), st.binary(max_size=40)))
def test_simulate_on_generated_configs(text: str, raw: bytes | None) -> None:
    def setup(root: Path) -> None:
        (root / "c.toml").write_bytes(raw if raw is not None else text.encode())

    _check(
        ["simulate", "--config", "c.toml", "--rerun", "none"],
        setup,
        lambda p: p in ("runs/run.csv", "runs/run.json", "runs/run.edges.csv"),
    )


# -- run files --------------------------------------------------------------------------
COLUMNS = ["time_s", "command_V", "encoder_counts", "angle_true_rad", "reference_rad", "angle_ref_rad", "x"]
CELLS = st.sampled_from(["0", "1", "-1", "2", "0.5", "nan", "inf", "", "a", "1e-3", "3"])


@st.composite
def run_files(draw: st.DrawFn) -> tuple[bytes, str, bytes | None, str | None]:
    rnd = draw(st.randoms(use_true_random=False))
    required = ["time_s", "command_V", "encoder_counts"]
    extra = draw(st.lists(st.sampled_from(COLUMNS[3:6]), max_size=3, unique=True))
    cols = _mostly(rnd, required + extra, [extra or ["x"], required[:2] + extra, [*required, "x"]])
    n = _mostly(rnd, 400, [0, 1, 3])
    well_formed = rnd.random() < 3 / 4
    rows = []
    for i in range(n):
        if well_formed:  # a plausible run: uniform time, a slow sine read by the encoder
            values = {
                "time_s": f"{i * 1e-4:.6g}",
                "command_V": "0.5",
                "encoder_counts": str(math.floor((3e-3 * math.sin(i / 5) + 7e-4) / 1.5707963e-3)),
                "angle_true_rad": f"{3e-3 * math.sin(i / 5):.9g}",
                "reference_rad": f"{3e-3 * math.sin(i / 5):.9g}",
                "angle_ref_rad": f"{3e-3 * math.sin(i / 5):.9g}",
                "x": "0",
            }
            rows.append(",".join(values[c] for c in cols))
        else:
            rows.append(",".join(draw(CELLS) for _ in cols))
    csv = (",".join(cols) + "\n" + "\n".join(rows) + "\n").encode()
    side: dict[str, Any] = {}
    for key, (valid, invalid) in {
        "format": ("rosdrill-run/1", ["other", 1, None]),
        "counts_per_rev": (4000, [0, -4, "4000", 1.5, True, None]),
        "torque_per_volt_Nm_per_V": (0.012, [0, -1, "x", math.inf, None]),
        "description": ("", [3, None]),
        "offset_angle_rad": (7e-4, [0.0, "a", 1.0, 1e-4]),
        "edges_file": ("r.edges.csv", ["../x.csv", 3, "none.csv"]),
    }.items():
        value = _mostly(rnd, valid, invalid)
        if value is not None and (key not in ("offset_angle_rad", "edges_file") or rnd.random() < 0.5):
            side[key] = value
    edges = None
    if rnd.random() < 0.3:
        edge_rows = draw(st.lists(st.tuples(CELLS, CELLS, CELLS), max_size=5))
        edges = (
            "time_s,counts_after,direction\n" + "\n".join(",".join(r) for r in edge_rows) + "\n"
        ).encode()
    json_out = _mostly(rnd, "d.json", [None, ".", "nowhere/d.json", "r.csv"])
    return csv, json.dumps(side), edges, json_out


@FUZZ
@given(run=run_files())
def test_descriptors_on_generated_run_files(run: tuple[bytes, str, bytes | None, str | None]) -> None:
    csv, side, edges, json_out = run

    def setup(root: Path) -> None:
        (root / "r.csv").write_bytes(csv)
        (root / "r.json").write_text(side)
        if edges is not None:
            (root / "r.edges.csv").write_bytes(edges)

    args = ["descriptors", "r.csv"] + (["--json", json_out] if json_out else [])
    _check(args, setup, lambda p: p == json_out)


# -- sweep files ------------------------------------------------------------------------
@st.composite
def sweeps(draw: st.DrawFn) -> str:
    rnd = draw(st.randoms(use_true_random=False))
    design = _mostly(rnd, rnd.choice(["grid", "random"]), ["other"])
    sweep = {
        "design": design,
        "duration_s": _mostly(rnd, 0.02, [0.0, -1.0, math.inf, math.nan, "0.01"]),
        "batch_size": _mostly(rnd, 2, [0, "a"]),
    }
    if design == "random":
        sweep["runs"] = _mostly(rnd, 3, [0, -1, "x"])
    fixed = draw(
        st.dictionaries(
            st.sampled_from(
                [
                    "amplitude_deg",
                    "counts_per_rev",
                    "inertia_kg_m2",
                    "controller",
                    "param.kp_V_per_rad",
                    "zzz",
                ]
            ),
            SCALARS,
            max_size=2,
        )
    )
    if design == "grid":
        vary_value = st.one_of(
            st.lists(st.sampled_from([0.2, 0.5, -1.0, 2.0, "a"]), max_size=2),
            st.fixed_dictionaries(
                {"linspace": st.lists(st.sampled_from([0.1, 0.9, 2, -3, "a"]), max_size=3)}
            ),
        )
    else:
        vary_value = st.one_of(
            st.fixed_dictionaries({"uniform": st.lists(st.sampled_from([0.1, 0.9, "a", 2.0]), max_size=3)}),
            st.fixed_dictionaries({"choice": st.lists(st.sampled_from([0.3, 0.6, "a"]), max_size=2)}),
        )
    vary = draw(
        st.dictionaries(st.sampled_from(["offset_over_resolution", "amplitude_deg"]), vary_value, max_size=1)
    )
    return _toml({"sweep": sweep, "fixed": fixed, "vary": vary})


@FUZZ
@given(text=sweeps())
def test_sweep_on_generated_sweep_files(text: str) -> None:
    def setup(root: Path) -> None:
        (root / "s.toml").write_text(text)

    _check(
        ["sweep", "s.toml", "--out", "out", "--workers", "1", "--no-progress"],
        setup,
        lambda p: p.startswith("out/") and (p.endswith(".parquet") or p.endswith("sweep.json")),
    )


# -- output paths -----------------------------------------------------------------------
PATHS = [
    "out.json",
    "exists.txt",
    "adir",
    "adir/out.json",
    "nowhere/deeper/out.json",
    "/proc/rosdrill.json",
    ".",
]


@FUZZ
@given(
    command=st.sampled_from(["simulate", "montecarlo", "descriptors"]),
    path=st.sampled_from(PATHS),
    rerun=st.sampled_from(["none", "save:adir", "save:x.rrd", "save:nowhere/x.rrd", "serve:0", "bogus"]),
)
def test_output_paths_of_every_command(command: str, path: str, rerun: str) -> None:
    def setup(root: Path) -> None:
        (root / "exists.txt").write_text("keep me\n")
        (root / "adir").mkdir()
        (root / "short.toml").write_text("[loop]\nduration_s = 0.02\n")
        if command == "descriptors":
            code, err = _run(["simulate", "--config", "short.toml", "--rerun", "none", "--out", "r"], root)
            assert code == 0, err

    if command == "simulate":
        args = ["simulate", "--config", "short.toml", "--summary-json", path, "--rerun", rerun]
        outputs = ("runs/run.csv", "runs/run.json", "runs/run.edges.csv", "runs/run.rrd", "x.rrd", path)
    elif command == "montecarlo":
        args = ["montecarlo", "--trials", "1", "--workers", "1", "--duration-s", "0.02", "--json", path]
        outputs = (path,)
    else:
        args = ["descriptors", "r/run.csv", "--json", path]
        outputs = (path,)
    _check(args, setup, lambda p: p in outputs)


# -- montecarlo flags -------------------------------------------------------------------
FLAG_VALUES = st.sampled_from(["1", "2", "0", "-1", "0.5", "x", "", "nan", "inf", "1e9"])


@FUZZ
@given(
    controller=st.sampled_from(["pid", "dwell-amplitude", "adaptive-steps", "bogus", ""]),
    trials=st.sampled_from(["1", "2", "0", "-3", "x", "1.5"]),
    seed=st.sampled_from(["0", "7", "-1", "x", "1e3"]),
    duration=st.sampled_from(["0.02", "0.02", "0.0", "-1", "1e-9", "nan", "inf", "x"]),
    params=st.lists(
        st.tuples(st.sampled_from(["kp_V_per_rad", "gain", "kd_V_s_per_rad", "x"]), FLAG_VALUES), max_size=2
    ),
    json_out=st.sampled_from([None, "mc.json"]),
    step=st.sampled_from([None, None, "5e-6", "2.5e-5", "7e-6", "0", "1e-4", "x", "nan"]),
)
def test_montecarlo_on_generated_flags(
    controller: str,
    trials: str,
    seed: str,
    duration: str,
    params: list[tuple[str, str]],
    json_out: str | None,
    step: str | None,
) -> None:
    args = ["montecarlo", "--controller", controller, "--trials", trials, "--seed", seed]
    args += ["--workers", "1", "--duration-s", duration]
    if step is not None:
        args += ["--physics-step-s", step]
    for name, value in params:
        args += ["--param", f"{name}={value}"]
    if json_out:
        args += ["--json", json_out]
    _check(args, lambda root: None, lambda p: p == json_out)


# -- calibrate inputs -------------------------------------------------------------------
def _calibration_csv(n: int, cols: list[str], bad_row: int, bad_col: int, bad_cell: str) -> bytes:
    """A plausible two-tone run with angle_ref_rad, one cell replaced where bad_row >= 0."""
    rows = []
    for i in range(n):
        theta = 3e-3 * math.sin(i / 5) + 1e-3 * math.sin(i / 37)
        values = {
            "time_s": f"{i * 1e-4:.6g}",
            "command_V": f"{0.5 * math.cos(i / 5) + 0.2 * math.cos(i / 37):.6g}",
            "encoder_counts": str(math.floor((theta + 7e-4) / 1.5707963e-3)),
            "angle_ref_rad": f"{theta:.9g}",
        }
        cells = [values[c] for c in cols]
        if i == bad_row:
            cells[bad_col % len(cells)] = bad_cell
        rows.append(",".join(cells))
    return (",".join(cols) + "\n" + "\n".join(rows) + "\n").encode()


@st.composite
def calibration_runs(draw: st.DrawFn) -> dict[str, Any]:
    """How to make a run with angle_ref_rad (mostly plausible), its sidecar, and the flags."""
    rnd = draw(st.randoms(use_true_random=False))
    n = _mostly(rnd, 3000, [0, 10, 1500])
    cols = _mostly(
        rnd,
        ["time_s", "command_V", "encoder_counts", "angle_ref_rad"],
        [["time_s", "command_V", "encoder_counts"], ["time_s", "command_V", "angle_ref_rad"]],
    )
    bad_row = draw(st.integers(-1, max(n - 1, -1))) if rnd.random() < 0.25 else -1
    side = {
        "format": _mostly(rnd, "rosdrill-run/1", ["x"]),
        "counts_per_rev": _mostly(rnd, 4000, [0, "4000", -1]),
        "torque_per_volt_Nm_per_V": _mostly(rnd, 0.012, [0, -0.1, "a", math.inf]),
        "description": "",
    }
    flags: list[str] = []
    if rnd.random() < 0.3:
        nominal = ["inertia,viscous_damping", "bogus", "", "inertia,,x", "encoder_hysteresis"]
        flags += ["--nominal", rnd.choice(nominal)]
    if rnd.random() < 0.2:
        flags += ["--validate", rnd.choice(["r.csv", "missing.csv", "."])]
    flags += ["--report", _mostly(rnd, "cal", [".", "exists.txt", "nowhere/deeper/cal", "/proc/cal"])]
    return {
        "n": n,
        "cols": cols,
        "bad_row": bad_row,
        "bad_col": draw(st.integers(0, 3)),
        "bad_cell": draw(CELLS),
        "side": json.dumps(side),
        "flags": flags,
    }


@settings(FUZZ, max_examples=30, phases=[Phase.explicit, Phase.generate])  # a shrink costs minutes
@given(run=calibration_runs())
def test_calibrate_on_generated_runs(run: dict[str, Any]) -> None:
    csv = _calibration_csv(run["n"], run["cols"], run["bad_row"], run["bad_col"], run["bad_cell"])

    def setup(root: Path) -> None:
        (root / "r.csv").write_bytes(csv)
        (root / "r.json").write_text(run["side"])
        (root / "exists.txt").write_text("keep me\n")

    flags = run["flags"]
    report = flags[flags.index("--report") + 1]
    _check(["calibrate", "r.csv", *flags], setup, lambda p: p.startswith(report.rstrip("/") + "/"))
