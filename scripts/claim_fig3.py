"""Encoder characteristic against the quantizer's, for several offsets.

Usage: python scripts/claim_fig3.py [--out DIR] [--quick]; writes the figure and prints the numbers.
"""

from rosdrill.analysis.claims import run_claim_script

if __name__ == "__main__":
    run_claim_script("fig3")
