"""The `paper` set reproduces its published self-stable range only when read as documented.

The published range is 10.25 .. 20.32 rad/s of rear-wheel speed.  Only the lower end (weave
speed) depends on the inertias; the capsize end does not, so each misreading below must move
the weave end (or lose the self-stable range altogether).
"""

import dataclasses

import numpy as np
import pytest

from fmu_plant.model.linear import NotSelfStableError, linearise
from fmu_plant.model.params import BicycleParameters, head_inertia_ground_axes, paper
from fmu_plant.model.whipple import Bicycle

PUBLISHED = np.array([10.25, 20.32])  # rad/s


def _range(params: BicycleParameters) -> np.ndarray:
    """Self-stable range in rear-wheel speed (rad/s); ValueError if there is none."""
    return np.array(linearise(Bicycle(params)).self_stable_speeds()) / params.R_r


def _with_head_tensor(params: BicycleParameters, tensor: np.ndarray) -> BicycleParameters:
    assert abs(tensor[0, 1]) < 1e-15 and abs(tensor[1, 2]) < 1e-15
    return dataclasses.replace(params, I_h_xx=tensor[0, 0], I_h_yy=tensor[1, 1],
                               I_h_zz=tensor[2, 2], I_h_xz=tensor[0, 2])  # fmt: skip


def _paper_head_tensor() -> np.ndarray:
    p = paper()
    return np.array([[p.I_h_xx, 0, p.I_h_xz], [0, p.I_h_yy, 0], [p.I_h_xz, 0, p.I_h_zz]])


def _head_numbers_in_ground_axes() -> BicycleParameters:
    """The paper's head numbers read as ground-parallel axes: head-axes tensor R^T I R."""
    p = paper()
    # R^T I R is R' I R'^T for the rotation R' of the opposite tilt
    mirrored = dataclasses.replace(p, lambda_=-p.lambda_)
    return _with_head_tensor(p, head_inertia_ground_axes(mirrored))


def _head_rotated_the_other_way() -> BicycleParameters:
    """The head-axes tensor R I R^T: the paper's numbers rotated by the tilt the wrong way."""
    p = paper()
    return _with_head_tensor(p, head_inertia_ground_axes(p))


def test_paper_range_matches_published():
    got = _range(paper())
    err = np.abs(got / PUBLISHED - 1)
    assert np.all(err < 0.01), f"self-stable range {got} rad/s vs published {PUBLISHED}"


def test_ground_axes_reading_is_the_inverse_rotation():
    p = paper()
    back = head_inertia_ground_axes(_head_numbers_in_ground_axes())
    np.testing.assert_allclose(back, _paper_head_tensor(), rtol=0, atol=1e-15)
    assert not np.allclose(head_inertia_ground_axes(p), _paper_head_tensor())


# margin: the least relative distance from the published range, at one end, that each reading must
# show.  The ground-parallel reading moves the weave end by 1.66 % (measured), so it gets 1 %, the
# acceptance band of the documented reading (which is off by 0.16 % there); the others get 2 %.
ALTERNATIVES = {
    "head inertia in ground-parallel axes": (_head_numbers_in_ground_axes, 0.01),
    "head inertia rotated the other way": (_head_rotated_the_other_way, 0.02),
    "I_s_xz sign flipped": (lambda: dataclasses.replace(paper(), I_s_xz=-paper().I_s_xz), 0.02),
    "I_h_xz sign flipped": (lambda: dataclasses.replace(paper(), I_h_xz=-paper().I_h_xz), 0.02),
}


@pytest.mark.parametrize("name", list(ALTERNATIVES))
def test_alternative_readings_miss_the_published_range(name):
    make, margin = ALTERNATIVES[name]
    try:
        got = _range(make())
    except NotSelfStableError as err:  # no self-stable range at all: it misses the published one
        print(f"{name}: {err}")
        return
    documented = _range(paper())
    err = np.abs(got / PUBLISHED - 1)
    assert np.max(err) > margin, (
        f"{name}: range {got} rad/s is within {margin:.0%} of published {PUBLISHED} "
        f"(documented reading: {documented})"
    )
