"""Closed loop, PID tuned to A_enc = 4 Delta: A12-b oscillates around the ideal bias.

Usage: python scripts/claim_fig6.py [--out DIR] [--quick]; writes the figure and prints the numbers.
"""

from rosdrill.analysis.claims import run_claim_script

if __name__ == "__main__":
    run_claim_script("fig6")
