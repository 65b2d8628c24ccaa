"""The target: another robot driving a predefined path (Section 4.5)."""
