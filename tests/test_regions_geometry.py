"""The geometry of the region campaigns (``thrust_nmpc/analysis/regions/geometry.py``): X_f along
directions of the augmented flight state, slice grids and directions checked."""

import numpy as np
import pytest

from thrust_nmpc.analysis import regions as R
from thrust_nmpc.errors import ParameterError


@pytest.fixture(scope="module")
def flight(flight_reference):
    """The flight NMPC-t problem (12 states: p, v, φ, θ, T, bias) and the flight u-NMPC scenario
    (conftest: the designs before the files' robustness tuning)."""
    return flight_reference

def test_flight_rays_live_on_the_translational_states(flight):
    """Rays over x..vz embedded in the 12-state model: X_f's radius along y is the one of its
    P-block in the yaw frame (rotated with ψ), and a bias direction is refused for rays."""
    pr = flight.problem
    names = pr.model.state_names
    D = R.embed_directions(np.eye(6)[[1]], ("x", "y", "z", "vx", "vy", "vz"), names)
    assert D.shape == (1, 12) and D[0, 1] == 1
    assert R.terminal_set_radius(pr, D[0], 0.0) == pytest.approx(np.sqrt(pr.delta / pr.P[1, 1]))
    # at ψ = π/2 the world y axis is the yaw frame's −x axis
    assert R.terminal_set_radius(pr, D[0], np.pi / 2) == pytest.approx(np.sqrt(pr.delta / pr.P[0, 0]))
    E, P_S = R.ray_subspace(pr, ("x", "y", "vx"), 0.0)
    np.testing.assert_allclose(P_S, pr.P[np.ix_([0, 1, 3], [0, 1, 3])])
    with pytest.raises(ParameterError, match="not an ellipsoid"):
        R.terminal_set_radius(pr, np.eye(12)[10], 0.0)


def test_slice_grids_and_directions_are_checked():
    names = ("x", "y", "z", "vx", "vy", "vz")
    g = R.SliceGrid.around(names, ("y", "vy"), (3, 4), {"y": 0.5}, psi=1.0)
    assert g.shape == (3, 4) and g.ranges == ((-0.5, 0.5), (-1.5, 1.5)) and g.label == "y-vy"
    for shape, words in [((1, 5), "grid size=1 must be an integer >= 2"), ((2.0, 5), "grid size=2.0 must be an integer"),
                         ((True, 5), "grid size=True"), ((2, 3, 4), "must be two sizes")]:
        with pytest.raises(ParameterError, match=words):
            R.SliceGrid(("y", "vy"), ((-1, 1), (-1, 1)), shape)
    with pytest.raises(ParameterError, match="psi=4.0 must be a number"):
        R.SliceGrid(("y", "vy"), ((-1, 1), (-1, 1)), (2, 2), psi=4.0)
    with pytest.raises(ParameterError, match="lo < hi"):
        R.SliceGrid(("y", "vy"), ((1, -1), (-1, 1)), (2, 2))
    with pytest.raises(ParameterError, match="range stop=inf must be a finite number"):
        R.SliceGrid(("y", "vy"), ((-1, float("inf")), (-1, 1)), (2, 2))
    D = R.random_directions(50, 3, seed=4)
    np.testing.assert_allclose(np.linalg.norm(D, axis=1), 1.0)
    np.testing.assert_array_equal(D, R.random_directions(50, 3, seed=4))
    for n in (0, 2.5, True):
        with pytest.raises(ParameterError, match="directions="):
            R.random_directions(n, 3)
    with pytest.raises(ParameterError, match="scale="):
        R.random_directions(3, 2, scale=[1.0, -1.0])
