"""Geometry shared by both systems: rotations, homographies, distortion, the pinhole camera, absolute orientation."""
