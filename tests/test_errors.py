"""The one error type for bad input crosses process boundaries intact."""

from __future__ import annotations

import pickle
from concurrent.futures import ProcessPoolExecutor

import pytest

from rosdrill.io.errors import InputError


def _fail(value: float) -> None:
    raise InputError("loop.duration_s", "a finite number > 0", value)


def test_input_error_pickles_with_its_field_and_range() -> None:
    e = pickle.loads(pickle.dumps(InputError("encoder.offset_angle", "in (0, resolution)", 2.0)))
    assert (e.field, e.allowed, e.got) == ("encoder.offset_angle", "in (0, resolution)", 2.0)
    assert str(e) == "encoder.offset_angle: must be in (0, resolution) (got 2.0)"


def test_input_error_from_a_worker_process_reaches_the_parent() -> None:
    with ProcessPoolExecutor(max_workers=1) as pool:
        with pytest.raises(InputError, match=r"loop\.duration_s: must be a finite number > 0 \(got -1\.0\)"):
            pool.submit(_fail, -1.0).result()
