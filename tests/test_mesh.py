import numpy as np
import pytest
import trimesh

from artcg.geometry.mesh import MeshError, load_mesh, to_y_up
from conftest import grid_quads, strip_vertices, write_obj


def test_all_quad_obj_comes_back_exactly(tmp_path):
    q = grid_quads(5, 3)
    v = strip_vertices(5, 3)
    m = load_mesh(write_obj(tmp_path / "s.obj", v, q))
    assert np.array_equal(m.quads, q) and m.recovered == 0
    assert np.allclose(m.vertices, v)


def test_triangulated_glb_is_recovered(tmp_path):
    q = grid_quads(8, 2)
    v = strip_vertices(8, 2)
    v[:, 0] += 0.5 * (1 - v[:, 1])
    tm = trimesh.Trimesh(v, trimesh.geometry.triangulate_quads(q), process=False)
    path = tmp_path / "s.glb"
    tm.export(path)
    m = load_mesh(path)
    assert len(m.quads) == len(q) and m.recovered == len(q) and len(m.triangles) == 0
    got = {frozenset(np.round(m.vertices[f], 6).tobytes() for f in quad) for quad in m.quads}
    want = {frozenset(np.round(v[f], 6).tobytes() for f in quad) for quad in q}
    assert got == want


def test_mixed_obj_keeps_quads_and_reports_ngons(tmp_path):
    v = strip_vertices(2, 2)
    faces = [[0, 1, 4, 3], [1, 2, 5], [2, 5, 4], [3, 4, 7, 6], [4, 5, 8, 7, 6]]
    m = load_mesh(write_obj(tmp_path / "m.obj", v, faces))
    assert m.ngons == 1
    assert len(m.quads) == 3 and m.recovered == 1


def test_z_up(tmp_path):
    v = np.array([[1.0, 2.0, 3.0]])
    assert np.allclose(to_y_up(v, "z"), [[1.0, 3.0, -2.0]])
    with pytest.raises(ValueError):
        to_y_up(v, "x")


@pytest.mark.parametrize("content, message", [
    (None, "no such file"),
    (b"", "empty"),
    (b"v 0 0 0\nv 1 0 0\nv 1 1 nan\nv 0 1 0\nf 1 2 3 4\n", "non-finite"),
    (b"v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 9\n", "out of range"),
    (b"\x00\x01\x02\xff\xfe junk" * 50, "binary"),
    (b"v 0 0 0\nv 1 0 0\n", "no faces"),
    (b"# nothing\n", "no vertices"),
])
def test_bad_input(tmp_path, content, message):
    path = tmp_path / "bad.obj"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(MeshError) as err:
        load_mesh(path)
    assert str(path) in str(err.value) and message in str(err.value)


def test_junk_glb_names_file(tmp_path):
    path = tmp_path / "bad.glb"
    path.write_bytes(b"not a gltf at all" * 10)
    with pytest.raises(MeshError, match="bad.glb"):
        load_mesh(path)
