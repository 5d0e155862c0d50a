"""geometry.orientation: every closed part turned to enclose a positive volume."""
import numpy as np

from mideform.geometry.orientation import outward_faces, signed_volumes
from mideform.geometry.shapes import icosphere


def test_outward_faces_makes_every_closed_part_enclose_a_positive_volume():
    V1, F1 = icosphere(1)
    V = np.vstack([V1, V1 + [3.0, 0, 0]])
    F = np.vstack([F1[:, ::-1], F1 + len(V1)])  # the first part inwards, the second outwards
    F[::7] = F[::7, ::-1]  # and some faces of each flipped against their neighbours
    out = outward_faces(V, F)
    assert sorted(map(tuple, np.sort(out, axis=1))) == sorted(map(tuple, np.sort(F, axis=1)))  # same triangles
    parts = np.r_[np.zeros(len(F1), int), np.ones(len(F1), int)]
    expected = signed_volumes(V1, F1, np.zeros(len(F1), int))[0]
    np.testing.assert_allclose(signed_volumes(V, out, parts), [expected, expected], rtol=1e-12)
    assert expected > 0
