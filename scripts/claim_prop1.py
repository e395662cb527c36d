"""Random (A12, bias, a), each classified by simulating the encoder, vs Prop. 1.

Usage: python scripts/claim_prop1.py [--out DIR] [--quick]; writes the figure and prints the numbers.
"""

from rosdrill.analysis.claims import run_claim_script

if __name__ == "__main__":
    run_claim_script("prop1")
