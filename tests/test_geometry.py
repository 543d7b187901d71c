import math

import pytest

from kappamap.geometry import (
    auto_timestep,
    contact_damping_ratio,
    drag_coefficient,
    species_counts,
    sphere_volume_sum,
    wall_radius,
)


def test_species_counts_paper_size():
    # N = 35^3 + 1: 21438 small (centre included) and 21438 large, as in NOTES.md
    assert species_counts(42876) == (21438, 21438)
    small, large = species_counts(2001)
    assert small + large == 2001 and small == large + 1


def test_wall_radius_reproduces_packing_fraction():
    for n, phi in [(42876, 0.70), (42876, 0.647), (2000, 0.65)]:
        r_out = wall_radius(n, phi)
        assert sphere_volume_sum(n) / (4 / 3 * math.pi * r_out**3) == pytest.approx(phi, rel=1e-14)
    # the paper's figure radius for phi = 0.70 (NOTES.md: 24.29 gives 0.700)
    assert wall_radius(42876, 0.70) == pytest.approx(24.29, abs=0.01)
    assert wall_radius(42876, 0.647) == pytest.approx(24.94, abs=0.01)


@pytest.mark.parametrize("phi", [0.0, 1.0, -0.1])
def test_wall_radius_rejects_bad_phi(phi):
    with pytest.raises(ValueError, match="phi"):
        wall_radius(1000, phi)


def test_timestep_rule_matches_calibrated_stable_steps():
    # ../shared/calibration: dt = 0.002 stable at k_n = 2e5; at k_n = 2000 and
    # phi = 0.70, 0.01 was silently unstable and 0.005 fine.
    assert auto_timestep(2e5, 500.0) == pytest.approx(0.85 * math.sqrt(1 / 2e5))
    assert auto_timestep(2e5, 500.0) <= 0.002
    assert auto_timestep(2000.0, 500.0) == pytest.approx(0.005)
    assert auto_timestep(2000.0, 0.0) == pytest.approx(0.85 * math.sqrt(1 / 2000))
    # stiffer contacts need smaller steps
    assert auto_timestep(2e6, 500.0) < auto_timestep(2e5, 500.0)


def test_drag_ratio_definition():
    # zeta = gamma / (2 sqrt(m k)): the calibration's drags 0.3 (k_n = 2000) and 3 (2e5)
    # are the same damping ratio, 0.00335
    assert drag_coefficient(0.3 / (2 * math.sqrt(2000)), 2000.0) == pytest.approx(0.3)
    assert drag_coefficient(0.00335, 2e5) == pytest.approx(3.0, rel=2e-3)


def test_contact_damping_ratio_scales_with_stiffness():
    assert contact_damping_ratio(500.0, 2000.0) == pytest.approx(0.5 * 500 * math.sqrt(0.5 / 2000))
    assert contact_damping_ratio(500.0, 2e5) == pytest.approx(contact_damping_ratio(500.0, 2000.0) / 10)
    assert contact_damping_ratio(500.0, 2000.0, 1e-4) == pytest.approx(contact_damping_ratio(500.0, 2000.0) * 0.1)
