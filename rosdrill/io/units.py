"""Degrees at the edges only: the one place where degrees become radians and back."""

from __future__ import annotations

import math

__all__ = ["deg_to_rad", "rad_to_deg"]


def deg_to_rad(angle_deg: float) -> float:
    return angle_deg * math.pi / 180.0


def rad_to_deg(angle_rad: float) -> float:
    return angle_rad * 180.0 / math.pi
