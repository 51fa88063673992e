"""System B as one instrument (seed 001 §2): the segmented tracker with the hand-over at 5 m, and its simulated approach."""
