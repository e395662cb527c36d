"""The rosdrill pytest plugin (installed with the package: the ``pytest11`` entry point).

Fixture ``rosdrill_run``: `rosdrill.run` bound to the test, ``rosdrill_run(config=None,
**overrides) -> Run``, and ``rosdrill_run.many(offsets, **overrides) -> list[Run]``
(`rosdrill.run_many`). When the test fails, every run it made is written under
``--rosdrill-artifacts DIR`` (default: the test's tmp path): the run file and its
rerun recording, with the command that opens it, in the test's report.

Options: ``--rosdrill-update-golden`` (`rosdrill.testing.assert_matches_golden`
writes its files instead of comparing), ``--rosdrill-artifacts DIR``.
"""

from __future__ import annotations

import re
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from rosdrill import testing


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("rosdrill")
    group.addoption(
        "--rosdrill-update-golden",
        action="store_true",
        default=False,
        help="write the golden files of rosdrill.testing.assert_matches_golden instead of comparing",
    )
    group.addoption(
        "--rosdrill-artifacts",
        metavar="DIR",
        default=None,
        help="where a failing test's rosdrill runs are written (default: the test's tmp path)",
    )


class RunFactory:
    """`rosdrill.run` for one test; remembers the runs it made, for the artifacts."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.runs: list[Any] = []

    def __call__(self, config: Any = None, **overrides: Any) -> Any:
        from rosdrill.api import run

        r = run(config, **overrides)
        self.runs.append(r)
        return r

    def many(self, offsets: Any, config: Any = None, **overrides: Any) -> list[Any]:
        from rosdrill.api import run_many

        rs = run_many(offsets, config, **overrides)
        self.runs.extend(rs)
        return rs


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    testing._CONTEXT["directory"] = Path(str(item.path)).parent
    testing._CONTEXT["update_golden"] = bool(item.config.getoption("--rosdrill-update-golden"))


def pytest_runtest_teardown(item: pytest.Item) -> None:
    testing._CONTEXT["directory"] = None


@pytest.fixture
def rosdrill_run(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[RunFactory]:
    factory = RunFactory(tmp_path)
    request.node._rosdrill_factory = factory
    yield factory


def _artifact_dir(item: pytest.Item, factory: RunFactory) -> Path:
    option = item.config.getoption("--rosdrill-artifacts")
    if option is None:
        return factory.tmp_path / "rosdrill-artifacts"
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", item.nodeid)[-120:]
    return Path(option) / safe


def _rerun_command(path: Path) -> str:
    viewer = Path(sys.executable).with_name("rerun")
    exe = str(viewer) if viewer.exists() else (shutil.which("rerun") or "rerun")
    return f"{exe} {path}"


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    report = yield
    factory = getattr(item, "_rosdrill_factory", None)
    if factory is None or not factory.runs or call.when != "call" or not report.failed:
        return report
    out = _artifact_dir(item, factory)
    lines = []
    try:
        for i, r in enumerate(factory.runs):
            name = f"run{i}"
            files = r.save(out, name)
            rrd = r.to_rerun(out / f"{name}.rrd")
            lines.append(
                f"run {i} (offset angle {r.offset_angle_rad:.6g} rad): {files[0]}; "
                f"open the recording with: {_rerun_command(rrd)}"
            )
    except Exception as exc:  # never hide the test's own failure behind this one
        lines.append(f"rosdrill: could not write the artifacts ({exc})")
    text = "\n".join(lines)
    report.sections.append(("rosdrill artifacts", text))
    return report
