"""The upright linearisation of the benchmark bicycle against Meijaard et al. (2007), section 5.

The published matrices are for (roll, steer right); this project steers left, so each published
2 x 2 matrix X maps to S X S with S = diag(1, -1).
"""

import numpy as np
import pytest

from fmu_plant.model.linear import linearise
from fmu_plant.model.params import benchmark
from fmu_plant.model.whipple import Bicycle

S = np.diag([1.0, -1.0])


@pytest.fixture(scope="module")
def bike():
    return Bicycle(benchmark())


@pytest.fixture(scope="module")
def model(bike):
    return linearise(bike)


def _sorted(ev):
    """Eigenvalues by real part (rounded, so conjugates tie), then imaginary part."""
    ev = np.asarray(ev, dtype=complex)
    return ev[np.lexsort((ev.imag, np.round(ev.real, 9)))]


@pytest.mark.parametrize("name", ["M", "C1", "K0", "K2"])
def test_matrices_equal_published(model, meijaard_reference, name):
    published = S @ np.array(meijaard_reference[name]) @ S
    computed = getattr(model, name)
    err = np.max(np.abs(computed - published))
    assert err < 1e-8, f"{name}: max |error| = {err:.3g}\n{computed}\nvs published\n{published}"


@pytest.mark.parametrize(("speed", "key"), [(0.0, "eigenvalues_v0"), (5.0, "eigenvalues_v5")])
def test_eigenvalues_equal_published(model, meijaard_reference, speed, key):
    rows = meijaard_reference[key]
    published = np.array([complex(*r) if isinstance(r, list) else complex(r) for r in rows])
    computed = _sorted(model.eigenvalues(speed))
    err = np.max(np.abs(computed - _sorted(published)))
    assert err < 1e-8, f"v = {speed} m/s: max |error| = {err:.3g}: {computed} vs {published}"


def test_weave_and_capsize_speeds(model, meijaard_reference):
    weave, capsize = model.weave_speed(), model.capsize_speed()
    assert abs(weave - meijaard_reference["weave_speed"]) < 1e-6, weave
    assert abs(capsize - meijaard_reference["capsize_speed"]) < 1e-6, capsize
    assert model.self_stable_speeds() == (weave, capsize)


def test_mass_matrix_symmetric_and_rear_wheel_decoupled(bike):
    M, _, _ = bike.equations(0.0, 0.0)
    np.testing.assert_array_equal(M, M.T)
    # Upright, lean and steer are odd under the left-right mirror, the rear-wheel angle is even.
    assert abs(M[0, 2]) < 1e-14 and abs(M[1, 2]) < 1e-14, M
    assert M[2, 2] > 0
