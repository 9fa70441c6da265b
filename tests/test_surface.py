import numpy as np
import pytest
import trimesh

from optcover.errors import MeshError, OptcoverError
from optcover.structure.patches import patch_counter, surface_patches
from optcover.structure.surface import inspection_points, load_surface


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


# --------------------------------------------------------------------------------------------
# compressed and archived files, and text that is not UTF-8


def _plain_and_packed(tmp_path):
    import gzip
    import zipfile

    box = trimesh.creation.box(extents=[1.0, 2.0, 0.5])
    box.apply_translation([0.0, 0.0, 1.5])
    plain = tmp_path / "box.stl"
    box.export(plain)
    data = plain.read_bytes()
    packed = {
        "box.stl.gz": gzip.compress(data),
        "gzip_inside.stl": gzip.compress(data),
        "box.zip": None,
        "zip_inside.stl": None,
    }
    for name in ("box.zip", "zip_inside.stl"):
        with zipfile.ZipFile(tmp_path / name, "w") as archive:
            archive.writestr("__MACOSX/._box.stl", b"resource fork")
            archive.writestr("readme.txt", "the box")
            archive.writestr("models/box.stl", data)
    for name, content in packed.items():
        if content is not None:
            (tmp_path / name).write_bytes(content)
    return plain, [tmp_path / name for name in packed]


def test_gzip_and_zip_meshes_load_like_the_plain_file(tmp_path):
    plain, packed = _plain_and_packed(tmp_path)
    reference = load_surface(plain)
    for path in packed:
        surface = load_surface(path)
        np.testing.assert_array_equal(surface.points, reference.points, err_msg=path.name)
        assert surface.sha256 != reference.sha256  # the file's own bytes, as the plan records


def test_checker_reads_packed_meshes_as_the_planner_does(tmp_path):
    from optcover import planner
    from optcover.check.checker import check_plan
    from optcover.config.options import PlannerOptions

    _, packed = _plain_and_packed(tmp_path)
    options = PlannerOptions(samples=30, roadmap_samples=200, verify=False)
    for path in packed[::3]:  # a .stl.gz and a .stl that is a zip
        plan = planner.plan(path, options)
        saved = plan.save(tmp_path / f"{path.name}.json")
        report = check_plan(saved)
        assert report.ok and report["mesh"].ok, report.format_report()


def test_text_meshes_that_are_not_utf8_load(tmp_path):
    """trimesh decodes Latin-1 text with charset_normalizer: a declared dependency."""
    box = trimesh.creation.box()
    box.apply_translation([0.0, 0.0, 1.5])
    obj = tmp_path / "box.obj"
    box.export(obj)
    obj.write_bytes(b"# exported by caf\xe9 CAD\n" + obj.read_bytes())
    stl = tmp_path / "box.stl"
    box.export(stl, file_type="stl_ascii")
    stl.write_bytes(stl.read_bytes().replace(b"solid", b"solid caf\xe9", 1))
    for path in (obj, stl):
        assert load_surface(path).n_points == 12, path.name


def test_a_missing_module_is_an_internal_error_not_bad_input(tmp_path, monkeypatch):
    """An ImportError while reading is our packaging's fault: never reported as a bad mesh."""
    import sys

    from optcover.errors import InternalError

    obj = tmp_path / "box.obj"
    trimesh.creation.box().export(obj)
    obj.write_bytes(b"# caf\xe9\n" + obj.read_bytes())
    monkeypatch.setitem(sys.modules, "charset_normalizer", None)  # import fails
    with pytest.raises(InternalError, match="charset_normalizer"):
        load_surface(obj)


def test_a_body_with_a_small_hole_still_counts_as_closed():
    """trimesh fills holes of a triangle or a quad when splitting the mesh into parts (with
    networkx, a declared dependency for this): a camera inside such a body is still rejected."""
    box = trimesh.creation.box()
    box.apply_translation([0.0, 0.0, 1.5])
    for missing in (1, 2):  # one triangle, one square side
        open_box = trimesh.Trimesh(box.vertices, box.faces[missing:])
        assert not open_box.is_watertight
        surface = load_surface(mesh=open_box)
        assert len(surface.closed_bodies) == 1
        assert surface.closed_bodies[0].contains([[0.0, 0.0, 1.5]]).all()
        assert surface.n_points == 12 - missing  # the filled hole is no surface to inspect


def test_flat_two_face_parts_are_not_inside_out(caplog):
    """Two faces back to back (found in the bunny scaled from millimetres) are closed with a volume
    of rounding noise, either sign: no warning, and no closed body to be inside of."""
    v = np.array(
        [[-0.03088450050354004, 0.1207509994506836, 0.0270181999206543],
         [-0.03127690124511719, 0.11989700317382812, 0.02838809967041016],
         [-0.03101529884338379, 0.1219010009765625, 0.025089599609375]]
    )  # fmt: skip
    pair = trimesh.Trimesh(v + [0, 0, 1], [[0, 1, 2], [1, 0, 2]], process=False)
    assert pair.is_watertight and pair.volume < 0  # the sign test alone calls it inside out
    box = trimesh.creation.box()
    box.apply_translation([0.0, 0.0, 1.5])
    wall = trimesh.Trimesh([[2, 0, 0], [2, 1, 0], [2, 0, 1]], [[0, 1, 2]])  # an open part
    with caplog.at_level("WARNING", logger="optcover"):
        surface = load_surface(mesh=trimesh.util.concatenate([box, pair, wall]))
    assert "inside out" not in caplog.text
    assert len(surface.closed_bodies) == 1 and len(surface.closed_bodies[0].faces) == 12
    box.invert()  # a real inside-out solid still warns
    with caplog.at_level("WARNING", logger="optcover"):
        load_surface(mesh=trimesh.util.concatenate([box, pair, wall]))
    assert "1 closed part(s) with 12 faces are inside out" in caplog.text


def _fine_box():
    # a 1 m cube above the floor, each side subdivided into 2 * 16 * 16 triangles
    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    vertices, faces = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, max_edge=0.07)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    mesh.apply_translation([0, 0, 1.0])
    return mesh


def test_patch_points_stand_for_their_patches():
    mesh = _fine_box()
    per_face = load_surface(mesh=mesh)
    patched = load_surface(mesh=mesh, point_spacing=0.25)
    assert per_face.point_spacing is None and patched.point_spacing == 0.25
    # a 1 m face cut by 0.25 m cells: at most 5 x 5 patches per side (the grid is not aligned to
    # the box), far fewer points than faces
    assert 6 * 16 <= patched.n_points <= 6 * 25 < per_face.n_points
    # the patches share out the whole area; each point is its face's centroid, with its normal
    np.testing.assert_allclose(patched.areas.sum(), per_face.areas.sum())
    tri = patched.mesh.triangles[patched.face_index]
    np.testing.assert_allclose(patched.points, tri.mean(axis=1), atol=1e-12)
    np.testing.assert_allclose(patched.normals, patched.mesh.face_normals[patched.face_index])
    # a patch never mixes sides of the box (26 normal bins)
    assert (np.abs(patched.normals).max(axis=1) > 0.999).all()


def test_many_faces_switch_to_patch_points_automatically():
    mesh = _fine_box()
    n_faces = load_surface(mesh=mesh).n_points
    small = load_surface(mesh=mesh, max_points=n_faces)  # not more than allowed: per face
    large = load_surface(mesh=mesh, max_points=200)
    assert small.point_spacing is None and small.n_points == n_faces
    assert abs(large.n_points / 200 - 1) <= 0.1 and large.n_points < n_faces  # 210: whole cells


@pytest.mark.parametrize("max_points", [500, 1000, 3000])
def test_the_automatic_spacing_keeps_the_points_near_max_points(max_points):
    # a sphere's patches span several normal bins: the side at which its area makes max_points
    # squares makes far more patches (1.5 to 2.3 times); the searched side lands near it
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.5)  # 20480 faces
    sphere.apply_translation([0.0, 0.0, 1.0])
    surface = load_surface(mesh=sphere, max_points=max_points)
    assert abs(surface.n_points / max_points - 1) <= 0.05
    first = load_surface(mesh=sphere, point_spacing=np.sqrt(sphere.area / max_points))
    assert first.n_points > 1.1 * max_points  # what the first guess alone made


@pytest.mark.parametrize("size", [0.01, 0.1, 0.7])
def test_patch_count_counts_the_patches(size):
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, size=(3000, 3))
    normals = rng.normal(size=(3000, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    count = patch_counter(points, normals)(size)
    assert count == len(surface_patches(points, normals, size)[1])


@pytest.mark.parametrize(
    "key, value", [("point_spacing", 0), ("point_spacing", -0.5), ("point_spacing", float("nan")),
                   ("point_spacing", "x"), ("max_points", 0), ("max_points", 2.5)],
)  # fmt: skip
def test_bad_point_spacing_or_max_points_is_refused(key, value):
    with pytest.raises(MeshError, match=key):
        load_surface(mesh=_fine_box(), **{key: value})


def test_closed_parts_are_those_trimesh_split_repairs_and_closes():
    # two boxes; a box without two faces (a hole of four edges: trimesh fills it); a cylinder
    # without its top (a loop of twelve edges: no repair closes it, and it is not copied out)
    from optcover.structure.surface import _closed_parts, _unclosable

    a, b = trimesh.creation.box(), trimesh.creation.box()
    b.apply_translation([3.0, 0.0, 0.0])
    quad = trimesh.creation.box()
    quad.apply_translation([6.0, 0.0, 0.0])
    quad.update_faces(np.arange(len(quad.faces))[2:])
    cup = trimesh.creation.cylinder(0.5, 1.0, sections=12)
    cup.apply_translation([9.0, 0.0, 0.0])
    cup.update_faces(~(cup.face_normals[:, 2] > 0.9))
    mesh = trimesh.util.concatenate([a, b, quad, cup])
    assert not mesh.is_watertight
    ours = sorted((len(p.faces), round(v, 9)) for p, v in _closed_parts(mesh))
    theirs = sorted(
        (len(p.faces), round(float(p.volume), 9))
        for p in mesh.split(only_watertight=False)
        if p.is_watertight
    )
    assert ours == theirs == [(12, 1.0), (12, 1.0), (12, 1.0)]
    components = trimesh.graph.connected_components(
        edges=mesh.face_adjacency, nodes=np.arange(len(mesh.faces)), min_len=1
    )
    hopeless = _unclosable(mesh, components)
    assert hopeless.sum() == 12 and not hopeless[: 3 * 12 - 2].any()  # the cup's rim faces


def test_a_hole_closed_within_its_component_is_not_taken_for_a_long_loop():
    # an octahedron without one face, its hole's edge 0-2 also shared by three faces of another
    # component: in the whole mesh the hole and those faces make one loop of five edges, but
    # within the octahedron's component it is a triangle, which trimesh fills (the reviewer's
    # case)
    from optcover.structure.surface import _closed_parts

    vertices = np.array(
        [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1],
         [0.3, 0.3, 2.0], [0.3, 0.6, 2.5], [0.6, 0.3, 2.5], [0.9, 0.9, 3.0]], dtype=float
    )  # fmt: skip
    octahedron = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5],
                  [0, 3, 5]]  # fmt: skip
    faces = np.array(octahedron[1:] + [[0, 2, 6], [2, 0, 7], [0, 2, 8], [0, 6, 7], [2, 7, 6],
                                       [0, 8, 9]])  # fmt: skip
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    ours = sorted(len(p.faces) for p, _ in _closed_parts(mesh))
    theirs = sorted(len(p.faces) for p in mesh.split(only_watertight=False) if p.is_watertight)
    assert ours == theirs and 8 in ours
