"""System A (seed 000): attitude from laser-beam vectors; wall cameras calibrated from nine surveyed points."""
