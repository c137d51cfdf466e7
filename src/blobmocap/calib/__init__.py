"""Camera rigs: reading and writing calibration files."""
