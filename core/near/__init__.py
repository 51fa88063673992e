"""System B near segment (seed 001 §4): P4P pose of the inner LED ring from one area camera, blob centroids, the tilt reference."""
