import numpy as np
import pytest
import trimesh

from optcover.errors import MeshError, OptcoverError
from optcover.surface import inspection_points, load_surface


def test_cube_points_are_face_centroids_with_unit_outward_normals(cube_stl):
    s = load_surface(cube_stl)
    assert s.n_points == 12
    np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0)
    # outward: normal points away from the cube centre
    assert (np.einsum("ij,ij->i", s.points - [0, 0, 1.5], s.normals) > 0).all()
    np.testing.assert_allclose(s.areas.sum(), 6.0)
    assert len(s.closed_bodies) == 1
    assert len(s.sha256) == 64


def test_subdivision_keeps_area_and_parent_faces():
    box = trimesh.creation.box(extents=[2.0, 1.0, 1.0])
    points, normals, areas, face_index = inspection_points(box, max_edge=0.3)
    assert len(points) > 12
    np.testing.assert_allclose(areas.sum(), box.area)
    np.testing.assert_allclose(normals, box.face_normals[face_index])


def test_scale_is_applied(cube_stl):
    s = load_surface(cube_stl, scale=0.001)
    np.testing.assert_allclose(np.ptp(s.mesh.vertices, axis=0), [0.001] * 3)


@pytest.mark.parametrize(
    "content, message",
    [
        (b"", "not a readable"),
        (b"hello world, not a mesh at all", "not a readable"),
    ],
)
def test_garbage_files_raise_mesh_error(tmp_path, content, message):
    path = tmp_path / "bad.stl"
    path.write_bytes(content)
    with pytest.raises(MeshError):
        load_surface(path)


def test_missing_file_and_unknown_type(tmp_path):
    with pytest.raises(MeshError, match="not found"):
        load_surface(tmp_path / "nope.stl")
    other = tmp_path / "mesh.xyz"
    other.write_text("1 2 3\n")
    with pytest.raises(MeshError, match="unsupported mesh type"):
        load_surface(other)


def test_nan_vertices_raise():
    mesh = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(MeshError, match="NaN or infinite"):
        load_surface(mesh=mesh)


def test_degenerate_faces_dropped_and_all_degenerate_raises():
    good = trimesh.creation.box()
    good.apply_translation([0, 0, 1])  # above the floor
    v = np.vstack([good.vertices, [[5, 5, 5], [6, 6, 6], [7, 7, 7]]])
    f = np.vstack([good.faces, [[8, 9, 10]]])  # a zero-area sliver
    s = load_surface(mesh=trimesh.Trimesh(v, f, process=False))
    assert s.n_points == 12
    flat = trimesh.Trimesh([[0, 0, 0], [1, 1, 1], [2, 2, 2]], [[0, 1, 2]], process=False)
    with pytest.raises(MeshError, match="degenerate"):
        load_surface(mesh=flat)


def test_empty_mesh_raises():
    with pytest.raises(MeshError, match="empty"):
        load_surface(mesh=trimesh.Trimesh())


def test_errors_are_value_errors():
    assert issubclass(MeshError, OptcoverError) and issubclass(OptcoverError, ValueError)


def test_point_cloud_is_not_a_mesh(tmp_path):
    cloud = trimesh.PointCloud(np.random.default_rng(0).random((20, 3)))
    path = tmp_path / "cloud.ply"
    cloud.export(path)
    with pytest.raises(MeshError):
        load_surface(path)
