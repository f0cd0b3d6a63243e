"""The drawn shapes (viz/meshes.py), which the renderer and the web viewer
both use: the tail fan and the films lie where the C++ aerodynamics puts
their patches, and the bone capsules span the MuJoCo capsules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from patagia.model.config import Config
from patagia.model.genome import random_genome
from patagia.sim.develop import develop, tail_frame
from patagia.viz import meshes

SEED = 4  # a random genome with a tail and twenty films


@pytest.fixture(scope="module")
def creature():
    cfg = Config()
    return develop(random_genome(np.random.default_rng(SEED), cfg.genome), cfg)


@pytest.mark.parametrize("bend, twist, spread", [(None, 0.0, None), (-0.4, 0.3, 2.0),
                                                 (0.5, -0.5, 0.6), (0.25, -0.2, 1.0)])
def test_tail_fan_has_the_core_tail_patches_centres_areas_and_normal(creature, bend, twist,
                                                                     spread):
    """Each half of the drawn fan has the centroid, area and normal of the C++ patch."""
    tail = creature.genome.tail
    assert tail.radius > 0
    b = tail.bend if bend is None else bend
    s = tail.spread if spread is None else spread
    tris = meshes.tail_triangles(creature, bend=bend, twist=twist, spread=spread, slices=400)
    core = creature.core.tail_patches(b, twist, s)
    normal = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    area = 0.5 * np.linalg.norm(normal, axis=1)
    np.testing.assert_allclose(normal / (2 * area[:, None]),
                               np.broadcast_to(core["normal"][0], normal.shape), atol=1e-9)
    centroid = tris.mean(axis=1)
    half = len(tris) // 2
    # the first half lies towards -side (side = normal x midline): the core's first patch
    for k, part in enumerate((slice(0, half), slice(half, None))):
        c = (area[part, None] * centroid[part]).sum(0) / area[part].sum()
        np.testing.assert_allclose(c, core["center"][k], atol=1e-4 * tail.radius)
        assert area[part].sum() == pytest.approx(core["area"][k], rel=1e-4)


def test_tail_triangles_are_the_local_fan_in_the_tail_frame(creature):
    """The viewer moves the local fan with develop.tail_frame; the renderer draws
    tail_triangles: the same triangles."""
    tail = creature.genome.tail
    verts, faces = meshes.tail_fan(tail.radius, 1.3, 12)
    assert verts.shape == (14, 3) and faces.shape == (12, 3) and faces.dtype == np.uint32
    placed = (creature.tail_vertex + verts @ tail_frame(0.2, -0.3).T)[faces]
    np.testing.assert_allclose(meshes.tail_triangles(creature, 0.2, -0.3, 1.3, slices=12),
                               placed, atol=1e-15)
    # without a fixed count: triangles no wider than 7.5 degrees, at least four
    assert len(meshes.tail_triangles(creature, spread=math.radians(100))) == 14
    assert len(meshes.tail_triangles(creature, spread=0.1)) == 4
    assert meshes.tail_triangles(creature, spread=0.0).shape == (0, 3, 3)


def test_film_meshes_are_the_aerodynamic_films(creature):
    """One triangle per film, on its body, with the normal of the core's film patches."""
    films = meshes.film_meshes(creature)
    assert len(films) == len(creature.films) > 0
    patches = creature.core.film_patches
    for m, film in zip(films, creature.films, strict=True):
        assert m.body == film.body
        np.testing.assert_array_equal(m.vertices, film.vertices)
        tri = m.vertices[m.faces[0]]
        n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        on_body = patches["body"] == film.body
        assert any(np.allclose(n / np.linalg.norm(n), p, atol=1e-9)
                   for p in patches["normal"][on_body])


def test_prism_thickens_a_triangle_along_its_normal():
    tri = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0]])
    p = meshes.prism(tri, 0.01)
    np.testing.assert_allclose(p, np.vstack([tri + [0, 0, 0.005], tri - [0, 0, 0.005]]))


def test_capsule_mesh_spans_the_capsule():
    verts, faces = meshes.capsule_mesh(0.05, 0.4)
    assert faces.max() < len(verts)
    np.testing.assert_allclose(verts[:, 2].min(), -0.45, atol=1e-12)
    np.testing.assert_allclose(verts[:, 2].max(), 0.45, atol=1e-12)
    np.testing.assert_allclose(np.hypot(verts[:, 0], verts[:, 1]).max(), 0.05, atol=1e-12)
