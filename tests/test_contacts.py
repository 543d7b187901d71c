import itertools
import math

import numpy as np
import pytest

from kappamap.contacts import (
    contact_changes,
    contact_network,
    contact_number,
    expected_pressure_ratio,
    hertz_force,
    rattlers,
    virial_pressure,
    wall_pressure,
)


def random_spheres(n, r_out, seed):
    rng = np.random.default_rng(seed)
    radii = rng.choice([0.5, 0.7], size=n)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    dist = (r_out - 0.4) * rng.random(n) ** (1 / 3)
    return direction * dist[:, None], radii


def test_contact_network_equals_brute_force():
    positions, radii = random_spheres(150, 4.0, 1)
    net = contact_network(positions, radii, 4.0)
    brute = []
    for i, j in itertools.combinations(range(len(radii)), 2):
        d = np.linalg.norm(positions[i] - positions[j])
        if radii[i] + radii[j] - d > 0:
            brute.append((i, j, radii[i] + radii[j] - d))
    assert [tuple(p) for p in net.pairs] == [(i, j) for i, j, _ in brute]
    np.testing.assert_allclose(net.overlap, [o for _, _, o in brute], rtol=0, atol=1e-15)
    wall = [i for i in range(len(radii)) if np.linalg.norm(positions[i]) + radii[i] > 4.0]
    assert net.wall.tolist() == wall
    # virial pressure against a plain loop
    force = sum(2000.0 * o * math.sqrt(o * radii[i] * radii[j] / (radii[i] + radii[j]))
                * np.linalg.norm(positions[i] - positions[j]) for i, j, o in brute)
    assert virial_pressure(net, 2000.0, 4.0) == pytest.approx(force / (3 * 4 / 3 * math.pi * 4.0**3), rel=1e-12)


def test_rattlers_removed_iteratively():
    # a chain: sphere 0 has 4 contacts only thanks to sphere 1, which has 1 contact
    positions = np.array([[0, 0, 0], [0.95, 0, 0], [-0.95, 0, 0], [0, 0.95, 0], [0, -0.95, 0],
                          [0, 0, 0.95], [5, 5, 5]], dtype=float)
    radii = np.full(7, 0.5)
    net = contact_network(positions, radii, 100.0)
    counts = net.contacts_per_sphere()
    assert counts.tolist() == [5, 1, 1, 1, 1, 1, 0]
    is_r = rattlers(net)
    assert is_r.all()  # everything collapses without a wall or a fixed sphere
    is_r = rattlers(net, fixed=np.array([True] + [False] * 6))
    assert not is_r[0] and is_r[1:].all()
    z_all, z = contact_number(net, is_r)
    assert z_all == pytest.approx(10 / 7)
    assert z == pytest.approx(0.0)


def test_contact_changes_match_by_id():
    positions, radii = random_spheres(120, 4.0, 2)
    ids = np.arange(1, 121)
    before = contact_network(positions, radii, 4.0)
    moved = positions.copy()
    moved[0] += 0.3
    perm = np.random.default_rng(3).permutation(120)
    after = contact_network(moved[perm], radii[perm], 4.0)
    broken, made = contact_changes(before, after, ids, ids[perm])
    after_same = contact_network(moved, radii, 4.0)
    b2, m2 = contact_changes(before, after_same, ids, ids)
    assert (broken, made) == (b2, m2)
    assert broken + made > 0
    assert contact_changes(before, contact_network(positions[perm], radii[perm], 4.0), ids, ids[perm]) == (0, 0)


def test_pressures_of_one_wall_contact():
    positions = np.array([[0.0, 0.0, 9.6]])
    forces = np.array([[0.0, 0.0, 2.0]])
    assert wall_pressure(forces, 10.0) == pytest.approx(2.0 / (4 * math.pi * 100))
    assert expected_pressure_ratio(positions, forces, 10.0) == pytest.approx(0.96)
    assert hertz_force(np.array([0.01]), np.array([0.25]), 100.0)[0] == pytest.approx(100 * 0.01 * 0.05)
