"""Seed 001: the PA quadratic (with its erratum), major intersections, two stations + prior."""

import numpy as np
from hypothesis import given, settings, strategies as st

from sw.terrestrial import (major_intersections_centroid, pa_quadratic, station_triangle_position,
                            two_station_position)


A_SIDE = 100.0
A, B, C_ST = np.array([A_SIDE, 0.0]), np.array([0.0, A_SIDE]), np.array([0.0, 0.0])
inside = st.tuples(st.floats(1, 98), st.floats(1, 98)).filter(lambda p: p[0] + p[1] < A_SIDE - 1)


def distances(p):
    p = np.atleast_2d(p)
    return (np.linalg.norm(p - A, axis=1), np.linalg.norm(p - B, axis=1), np.linalg.norm(p - C_ST, axis=1))


@settings(max_examples=100, deadline=None)
@given(st.lists(inside, min_size=1, max_size=20))
def test_station_triangle_round_trip(points):
    p = np.array(points)
    pa, pb, pc = distances(p)
    xy, x, status = station_triangle_position(pb - pa, pc - pa, A_SIDE)
    assert (status == "ok").all()
    np.testing.assert_allclose(x, pa, rtol=1e-9)
    np.testing.assert_allclose(xy, p, atol=1e-7)


def test_erratum_3_printed_linear_coefficient_fails():
    p = np.array([[20.0, 30.0]])
    pa, pb, pc = distances(p)
    i, j, a = pb - pa, pc - pa, A_SIDE
    q2, q1, q0 = pa_quadratic(i, j, a)
    assert abs(q2 * pa ** 2 + q1 * pa + q0) < 1e-6 * abs(q0)              # derived: PA is a root
    printed = 4 * i ** 3 - 6 * i * j ** 2 - 4 * i * a ** 2 - 2 * j * i ** 2 - 4 * j * a ** 2
    roots = np.roots([q2[0], printed[0], q0[0]])
    assert np.all(np.abs(roots - pa[0]) > 1.0)                             # printed: it is not


def test_major_intersections_both_cases():
    p = np.array([[30.0, 25.0]])
    centres = np.array([A, B, C_ST])
    r = np.stack(distances(p), axis=1)
    xy, pts = major_intersections_centroid(centres, r)
    np.testing.assert_allclose(xy, p, atol=1e-9)                            # exact radii
    # First case (Fig. 4): radii too long, every pair meets inside the third circle.
    xy_long, pts_long = major_intersections_centroid(centres, r * 1.03)
    for k, other in enumerate((2, 0, 1)):
        assert np.linalg.norm(pts_long[0, k] - centres[other]) <= (r * 1.03)[0, other]
    # Second case (Fig. 5): radii too short, no internal intersections.
    xy_short, pts_short = major_intersections_centroid(centres, r * 0.97)
    for k, other in enumerate((2, 0, 1)):
        assert np.linalg.norm(pts_short[0, k] - centres[other]) > (r * 0.97)[0, other]
    for est in (xy_long, xy_short):
        assert np.linalg.norm(est - p) < 5.0          # within the small polygon the radii span


def test_two_stations_with_a_prior():
    p = np.array([[30.0, 25.0], [60.0, -20.0]])
    pa, _, pc = distances(p)
    xy, status = two_station_position(A, pa, C_ST, pc, prior=p + 3.0)
    assert (status == "ok").all()
    np.testing.assert_allclose(xy, p, atol=1e-9)
