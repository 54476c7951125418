"""`face_components` (libigl's vertex components) numbers the parts exactly as a graph search
over the vertices does (SciPy's connected components, the oracle here): the same count, the
same label for every face, vertices no face uses counted as their own components."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from models.scene.parts import face_components


def _oracle(faces: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray]:
    rows = np.repeat(faces[:, 0], 2)
    cols = faces[:, 1:].reshape(-1)
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n_vertices,) * 2)
    n, vlabel = connected_components(graph, directed=False)
    return n, vlabel[faces[:, 0]]


@pytest.mark.parametrize("seed", range(4))
def test_face_components_match_a_graph_search_over_the_vertices(seed):
    rng = np.random.default_rng(seed)
    for _ in range(100):
        n_vertices = int(rng.integers(1, 120))
        faces = rng.integers(0, n_vertices, (int(rng.integers(0, 80)), 3))
        if rng.random() < 0.5:  # the last vertices used by no face
            faces = faces % max(1, n_vertices // 2)
        n, label = face_components(faces, n_vertices)
        n_ref, label_ref = _oracle(faces, n_vertices)
        assert n == n_ref
        np.testing.assert_array_equal(label, label_ref)


def test_two_triangles_sharing_a_vertex_are_one_part_and_a_lone_vertex_counts():
    faces = np.array([[0, 1, 2], [2, 3, 4], [5, 6, 7]])
    n, label = face_components(faces, 9)
    assert n == 3 and label.tolist() == [0, 0, 1]
