import json
import warnings

import numpy as np
import pytest
import trimesh
from shapes import l_block, u_block

from drystack.errors import DrystackError, DrystackWarning
from drystack.stones import StoneConfig, load_stone, load_stone_set, stone_from_mesh

RHO = 2650.0


def test_box_mass_and_inertia_match_analytic_values():
    a, b, c = 0.08, 0.06, 0.04
    stone = stone_from_mesh(trimesh.creation.box([a, b, c]), "box")
    m = RHO * a * b * c
    assert stone.mass_kg == pytest.approx(m, rel=0.01)
    expected = sorted(
        [m / 12 * (b * b + c * c), m / 12 * (a * a + c * c), m / 12 * (a * a + b * b)]
    )
    assert np.allclose(stone.inertia_kg_m2, expected, rtol=0.01)


def test_ellipsoid_mass_and_inertia_match_analytic_values():
    a, b, c = 0.05, 0.035, 0.02  # semi-axes
    mesh = trimesh.creation.icosphere(subdivisions=5)
    mesh.apply_scale([a, b, c])
    stone = stone_from_mesh(mesh, "ellipsoid")
    m = RHO * 4 / 3 * np.pi * a * b * c
    assert stone.mass_kg == pytest.approx(m, rel=0.01)
    expected = sorted([m / 5 * (b * b + c * c), m / 5 * (a * a + c * c), m / 5 * (a * a + b * b)])
    assert np.allclose(stone.inertia_kg_m2, expected, rtol=0.01)


def test_loaded_stone_has_its_centre_of_mass_at_the_origin_and_principal_axes(tmp_path):
    mesh = trimesh.creation.box([0.09, 0.05, 0.03])
    mesh.apply_transform(
        trimesh.transformations.random_rotation_matrix(np.random.default_rng(3).random(3))
    )
    mesh.apply_translation([0.4, -0.2, 1.1])
    path = tmp_path / "offset.stl"
    mesh.export(path)
    stone = load_stone(path)
    local = stone.mesh
    assert np.linalg.norm(local.center_mass) < 1e-9
    inertia = local.moment_inertia
    assert np.max(np.abs(inertia - np.diag(np.diag(inertia)))) < 1e-9 * np.max(inertia)
    # x is the long axis, z the short one
    assert np.allclose(stone.extents_m, [0.09, 0.05, 0.03], atol=1e-6)
    assert np.allclose(local.extents, [0.09, 0.05, 0.03], atol=1e-6)
    # the transform back to the file frame restores the file's vertices
    back = (stone.file_from_stone[:3, :3] @ stone.vertices.T).T + stone.file_from_stone[:3, 3]
    assert np.allclose(
        np.sort(back, axis=0), np.sort(np.asarray(trimesh.load(path).vertices), axis=0), atol=1e-6
    )


def test_manifest_mass_overrides_density_and_scales_inertia(tmp_path):
    trimesh.creation.box([0.1, 0.05, 0.04]).export(tmp_path / "a.obj")
    trimesh.creation.box([100.0, 50.0, 40.0]).export(tmp_path / "b.obj")  # in millimetres
    manifest = {
        "format": "drystack.stones/1",
        "stones": [
            {"id": "a", "mesh": "a.obj", "mass": 0.5, "friction": 0.6},
            {"id": "b", "mesh": "b.obj", "scale": 0.001, "density": 2000},
        ],
    }
    (tmp_path / "stones.json").write_text(json.dumps(manifest))
    a, b = load_stone_set(tmp_path)
    assert a.mass_kg == 0.5 and a.friction == 0.6
    assert a.inertia_kg_m2[2] == pytest.approx(0.5 / 12 * (0.1**2 + 0.05**2), rel=1e-6)
    assert b.mass_kg == pytest.approx(2000 * 0.1 * 0.05 * 0.04, rel=1e-6)
    assert b.friction == 0.7


def test_convex_stone_uses_its_hull_and_a_concave_one_is_decomposed():
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    assert box.convex
    ell = stone_from_mesh(l_block(), "L")
    assert len(ell.parts) >= 2
    # the parts cover the L and stay inside its hull
    hull_volume = ell.mesh.convex_hull.volume
    parts_volume = sum(trimesh.convex.convex_hull(p).volume for p in ell.parts)
    assert ell.volume_m3 * 0.9 < parts_volume < hull_volume


def test_decomposition_is_cached_on_disk(monkeypatch):
    import coacd

    mesh = u_block()
    first = stone_from_mesh(mesh, "u")
    from drystack.fileio import cache_dir

    assert any(cache_dir("coacd").glob("*.npz"))

    def refuse(*args, **kwargs):
        raise AssertionError("CoACD ran again although the decomposition is cached")

    monkeypatch.setattr(coacd, "run_coacd", refuse)
    second = stone_from_mesh(mesh, "u")
    assert len(first.parts) == len(second.parts)
    assert all(np.array_equal(p, q) for p, q in zip(first.parts, second.parts))


def test_generated_stones_are_convex_enough_for_their_hull(shale_stones):
    assert all(s.convex for s in shale_stones)
    assert all(s.watertight for s in shale_stones)


# -- bad input: one line, naming the file --------------------------------------------------


def _one_line_error(excinfo, *needles):
    msg = str(excinfo.value)
    assert "\n" not in msg
    for n in needles:
        assert n in msg, msg


def test_missing_file(tmp_path):
    with pytest.raises(DrystackError) as e:
        load_stone(tmp_path / "nope.obj")
    _one_line_error(e, "nope.obj", "no such file")


def test_unsupported_format(tmp_path):
    p = tmp_path / "stone.txt"
    p.write_text("hello")
    with pytest.raises(DrystackError) as e:
        load_stone(p)
    _one_line_error(e, "stone.txt", "unsupported")


def test_unreadable_and_empty_files(tmp_path):
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"ply\nformat nonsense\n\x00\x01\x02")
    with pytest.raises(DrystackError) as e:
        load_stone(garbage)
    _one_line_error(e, "garbage.ply")
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    with pytest.raises(DrystackError) as e:
        load_stone(empty)
    _one_line_error(e, "empty.obj", "no triangles")


def test_degenerate_flat_mesh(tmp_path):
    flat = trimesh.Trimesh(
        [[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], [[0, 1, 2], [0, 2, 3]]
    )
    p = tmp_path / "flat.obj"
    flat.export(p)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(DrystackError) as e:
            load_stone(p)
    _one_line_error(e, "flat.obj", "degenerate")


@pytest.mark.parametrize(
    "factor,unit,suggest",
    [(1000.0, "millimetres", "--scale 0.001"), (100.0, "centimetres", "--scale 0.01")],
)
def test_mesh_in_other_units_is_refused_with_a_scale_hint(tmp_path, factor, unit, suggest):
    p = tmp_path / "big.stl"
    trimesh.creation.box([0.08 * factor, 0.06 * factor, 0.04 * factor]).export(p)
    with pytest.raises(DrystackError) as e:
        load_stone(p)
    _one_line_error(e, "big.stl", unit, suggest)
    stone = load_stone(p, scale=1 / factor)
    assert stone.extents_m[0] == pytest.approx(0.08)


def test_hole_is_repaired_with_a_warning(tmp_path):
    box = trimesh.creation.box([0.08, 0.06, 0.04])
    box.update_faces(np.arange(len(box.faces)) != 0)  # one triangle missing
    p = tmp_path / "holed.obj"
    box.export(p)
    with pytest.warns(DrystackWarning, match="repaired"):
        stone = load_stone(p)
    assert stone.watertight
    assert stone.mass_kg == pytest.approx(RHO * 0.08 * 0.06 * 0.04, rel=0.01)


def test_unrepairable_mesh_falls_back_to_its_hull_with_a_warning(tmp_path):
    box = trimesh.creation.box([0.08, 0.06, 0.04])
    # a fin: a triangle on one of the box's edges makes that edge non-manifold
    edge = box.edges_unique[0]
    tip = box.vertices[edge].mean(axis=0) * 2.5
    vertices = np.vstack([box.vertices, tip])
    faces = np.vstack([box.faces, [[edge[0], edge[1], len(box.vertices)]]])
    p = tmp_path / "soup.obj"
    trimesh.Trimesh(vertices, faces, process=False).export(p)
    with pytest.warns(DrystackWarning, match="convex hull"):
        stone = load_stone(p)
    assert not stone.watertight
    assert stone.volume_m3 > 0


def test_bad_manifests(tmp_path):
    trimesh.creation.box([0.08, 0.06, 0.04]).export(tmp_path / "a.obj")
    (tmp_path / "stones.json").write_text("{not json")
    with pytest.raises(DrystackError) as e:
        load_stone_set(tmp_path)
    _one_line_error(e, "stones.json")
    (tmp_path / "stones.json").write_text(json.dumps({"format": "other/1", "stones": []}))
    with pytest.raises(DrystackError) as e:
        load_stone_set(tmp_path)
    _one_line_error(e, "stones.json", "format")
    (tmp_path / "stones.json").write_text(
        json.dumps({"format": "drystack.stones/1", "stones": [{"mesh": "a.obj", "mass": -1}]})
    )
    with pytest.raises(DrystackError) as e:
        load_stone_set(tmp_path)
    _one_line_error(e, "mass")


def test_empty_folder(tmp_path):
    with pytest.raises(DrystackError) as e:
        load_stone_set(tmp_path)
    _one_line_error(e, str(tmp_path), "no mesh files")


def test_config_threshold_controls_decomposition():
    ell = stone_from_mesh(l_block(), "L", config=StoneConfig(convex_solidity=0.1))
    assert ell.convex
