"""The encoder hysteresis band the bench calibration fits, in standard deviations of the
estimated reference noise: what `HYSTERESIS_NOISE_SIGMAS` is chosen from.

    python scripts/hysteresis_bands.py --family heldout25 [--out DIR] [--only clean-6,...]

Each case with an encoder hysteresis (and each ``--only`` case) is simulated, or read
from ``DIR`` where `scripts/calibration_cases.py --out DIR` kept it, and calibrated as
`calibration_cases.py` does (`calibrate(..., simulate=False)`). One row per case: the
fitted band, the position noise the calibration estimated and the declared one, their
ratios, the held-out count mismatch without and with the band, and whether it was added.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any


def main() -> None:
    from rosdrill.identify import calibration as cal
    from rosdrill.identify.benchsim import run_case
    from rosdrill.identify.families import load_family

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", required=True)
    ap.add_argument("--out", help="the runs of `calibration_cases.py --out` (else simulated afresh)")
    ap.add_argument("--only", default="", help="comma-separated case names, besides the hysteresis ones")
    args = ap.parse_args()
    extra = {n for n in args.only.split(",") if n}
    cases = [c for c in load_family(args.family) if "encoder_hysteresis" in c.effects or c.name in extra]
    seen: dict[str, Any] = {}
    encoder = cal.Calibrator._encoder

    def spy(*a: Any) -> dict[str, Any]:  # the noise the calibration judges the band against
        out = encoder(*a)
        seen.update(noise=a[-1], out=out)
        return out

    cal.Calibrator._encoder = staticmethod(spy)  # type: ignore[method-assign]
    print(f"bound: {cal.HYSTERESIS_NOISE_SIGMAS:g} standard deviations of the estimated noise")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out) if args.out else Path(tmp)
        for case in cases:
            path = root / f"{case.name}.csv"
            if not path.exists():
                run_case(case).save(root / case.name)
            seen.clear()
            cal.calibrate(path, simulate=False)
            enc = seen["out"]["encoder"] or {}
            band, noise = float(enc.get("hysteresis_rad", 0.0)), float(seen["noise"])
            truth = "hysteresis" if "encoder_hysteresis" in case.effects else "none"
            est, declared = band / max(noise, 1e-30), band / max(case.noise_rad, 1e-30)
            before, after = enc.get("mismatch_held", 0.0), enc.get("hyst_mismatch_held", 0.0)
            print(
                f"{case.name:40s} {truth:10s} band {band:.3e} rad, noise {noise:.3e} (declared "
                f"{case.noise_rad:.3e}): {est:7.1f} / {declared:7.1f} deviations; "
                f"mismatch {before:.4f} -> {after:.4f}; added {seen['out']['hysteresis']}",
                flush=True,
            )


if __name__ == "__main__":
    main()
