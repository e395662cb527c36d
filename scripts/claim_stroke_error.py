"""A_enc = 4 Delta with 0.4 deg desired: actual stroke anywhere in (3, 5) Delta.

Usage: python scripts/claim_stroke_error.py [--out DIR] [--quick]; writes the figure and prints the numbers.
"""

from rosdrill.analysis.claims import run_claim_script

if __name__ == "__main__":
    run_claim_script("stroke_error")
