"""Eq. (4) reconstruction error: edge timestamps, and sampled counts at 10-100 kHz.

Usage: python scripts/claim_eq4.py [--out DIR] [--quick]; writes the figure and prints the numbers.
"""

from rosdrill.analysis.claims import run_claim_script

if __name__ == "__main__":
    run_claim_script("eq4")
