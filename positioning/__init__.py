"""The positioning service: ceiling cameras and their fusion center (Section 4.5)."""
