"""System B far segment (seed 001 §3): line-scan CCDs behind cylindrical lenses, total-station calibration, strobed outer LEDs."""
