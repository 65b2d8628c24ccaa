"""The Chapter 4 acceptance of ``ch4-flock-30``, shared by the in-process and multi-process tests."""

from __future__ import annotations

from typing import Any


def assert_flocks_safely(s: Any, mt: dict[str, Any]) -> None:
    """Claim (c), Figs 4.6-4.7: no contact, simulators r_c apart, one flock at the target's
    velocity, every robot within d_e of its simulator, and r' <= r - 2 d_e (Section 4.3.2)."""
    assert mt["collisions_robot_robot"] == 0 and mt["collisions_robot_target"] == 0
    assert mt["min_simulator_distance_m"] >= s.flocking.r_c_m
    assert mt["final_components"] == 1
    assert mt["final_speed_mismatch_mps"] < 0.05 * s.target.speed_mps
    assert mt["max_tracking_error_m"] < s.design.d_e_m
    assert s.flocking.r_i_m <= s.radio.range_m - 2 * s.design.d_e_m
