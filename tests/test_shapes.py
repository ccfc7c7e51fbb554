"""Imposed shapes: geometry, centroid, rotation, recovered mode amplitudes, input errors."""

import numpy as np
import pytest

from helpers import kernel_error
from openmm_sedim.model.modes import beam_modes, mode_amplitudes
from openmm_sedim.model.shapes import imposed_shape, stacked_pair

N = 31


def test_straight_rod_is_on_x_axis_with_unit_bonds():
    r = imposed_shape(N)
    assert r.shape == (N, 3) and r.dtype == np.float64
    np.testing.assert_allclose(np.diff(r[:, 0]), 1.0, rtol=0, atol=1e-13)
    assert np.all(r[:, 1:] == 0.0)
    np.testing.assert_allclose(r.mean(axis=0), 0.0, atol=1e-13)


def test_centroid_and_rotation():
    center = np.array([1.5, -2.0, 7.0])
    center.setflags(write=False)  # input must not be modified
    r0 = imposed_shape(N, 0.8, 0.3)
    r = imposed_shape(N, 0.8, 0.3, center=center, rotation_deg=90.0)
    np.testing.assert_allclose(r.mean(axis=0), center, atol=1e-12)
    # 90° about z: (x, y, z) -> (−y, x, z)
    np.testing.assert_allclose(r - center, np.column_stack([-r0[:, 1], r0[:, 0], r0[:, 2]]), atol=1e-12)


def test_shape_is_the_sampled_eigenfunction():
    phi = beam_modes(N, 5)
    r = imposed_shape(N, 1.0, 0.5)
    z = phi[2] + 0.5 * phi[4]
    np.testing.assert_allclose(r[:, 2], z - z.mean(), atol=1e-14)


def test_mode_amplitudes_recover_the_imposed_chi():
    # Exact up to the grid non-orthogonality of the sampled modes (~1 %, CONVENTIONS.md).
    chi = mode_amplitudes(imposed_shape(N, 1.0, 0.0), N)[0]
    assert chi[2, 2] == pytest.approx(1.0, rel=1e-2)
    assert abs(chi[4, 2]) < 2e-2
    np.testing.assert_allclose(chi[1, 0], np.sqrt(30.0**3 / 12.0), rtol=1e-2)


def test_stacked_pair_centroids():
    pos = stacked_pair(N, 90.0, chi2z=1.0)
    np.testing.assert_allclose(pos[:N].mean(axis=0), [0, 0, -45.0], atol=1e-12)
    np.testing.assert_allclose(pos[N:].mean(axis=0), [0, 0, 45.0], atol=1e-12)
    np.testing.assert_allclose(pos[N:] - pos[:N], np.tile([0, 0, 90.0], (N, 1)), atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, key",
    [
        (dict(beads=2), "beads"),
        (dict(beads=N, center=(0, 0)), "center"),
        (dict(beads=N, chi2z=np.nan), "chi2z"),
        (dict(beads=N, rotation_deg="x"), "rotation"),
        (dict(beads=N, b=0.0), "b"),
    ],
)
def test_bad_input_names_the_key(kwargs, key):
    with kernel_error(key):
        imposed_shape(**kwargs)


def test_stacked_pair_rejects_nonpositive_d():
    with kernel_error("d"):
        stacked_pair(N, 0.0)
