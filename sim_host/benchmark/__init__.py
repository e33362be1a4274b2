"""The MM-EQA benchmark: questions, calibration pairs and benchmark files."""
