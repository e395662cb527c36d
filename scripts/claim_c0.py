"""Eq. (20) against the numerically integrated mean of theta_enc.

Usage: python scripts/claim_c0.py [--out DIR] [--quick]; writes the figure and prints the numbers.
"""

from rosdrill.analysis.claims import run_claim_script

if __name__ == "__main__":
    run_claim_script("c0")
