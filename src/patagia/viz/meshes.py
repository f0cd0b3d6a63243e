"""The creature's drawn shapes, built once for the renderer (`render.py`) and
the web viewer (`viewer.py`): the films and the tail fan as triangles in
their bodies' frames, thin prisms of them, and the capsules of the bones.

The tail is the fan of cpp/aero.cc tail_patches: radius and spread of the
genome (or a brain's tail output), vertex at creature.tail_vertex, in the
frame of develop.tail_frame (midline, side, normal); the film triangles are
the ones the aerodynamics uses (normal by the right-hand rule)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..sim.develop import Creature

TAIL_SLICE = math.radians(7.5)  # the widest angle of one tail triangle, when not fixed


@dataclass(frozen=True)
class BodyMesh:
    """A triangle mesh fixed to one MuJoCo body."""

    body: int              # MuJoCo body id
    vertices: np.ndarray   # (V, 3) in the body's frame, m
    faces: np.ndarray      # (F, 3) uint32 vertex indices, counter-clockwise about the normal


def film_meshes(creature: Creature) -> list[BodyMesh]:
    """Each film as one triangle in its child body's frame."""
    face = np.array([[0, 1, 2]], dtype=np.uint32)
    return [BodyMesh(body=f.body, vertices=np.asarray(f.vertices, dtype=np.float64), faces=face)
            for f in creature.films]


def tail_slices(spread: float) -> int:
    """Triangles of a tail fan of `spread` rad when the caller does not fix them."""
    return max(4, math.ceil(spread / TAIL_SLICE))


def tail_fan(radius: float, spread: float, slices: int) -> tuple[np.ndarray, np.ndarray]:
    """The tail fan in its own frame: vertex at the origin, midline x, side y,
    normal z; (slices + 2, 3) vertices and (slices, 3) faces (vertex, arc k,
    arc k + 1: the right-hand normal is +z). develop.tail_frame turns it into
    the fuselage frame."""
    phi = np.linspace(-spread / 2, spread / 2, slices + 1)
    verts = np.vstack([np.zeros(3), np.column_stack(
        [radius * np.cos(phi), radius * np.sin(phi), np.zeros_like(phi)])])
    faces = np.array([(0, k + 1, k + 2) for k in range(slices)], dtype=np.uint32)
    return verts, faces


def tail_triangles(creature: Creature, bend: float | None = None, twist: float = 0.0,
                   spread: float | None = None, slices: int | None = None) -> np.ndarray:
    """The tail at (bend, twist, spread) (None: the genome's) as (slices, 3, 3)
    triangles in the fuselage frame; none for a tail of no radius or spread."""
    from ..sim.develop import tail_frame

    tail = creature.genome.tail
    bend = tail.bend if bend is None else bend
    spread = tail.spread if spread is None else spread
    if not (tail.radius > 0 and spread > 0):
        return np.zeros((0, 3, 3))
    verts, faces = tail_fan(tail.radius, spread, slices or tail_slices(spread))
    return (creature.tail_vertex + verts @ tail_frame(bend, twist).T)[faces]


def prism(triangle: np.ndarray, thickness: float) -> np.ndarray:
    """The six vertices of `triangle` (3, 3) thickened by `thickness` along its normal."""
    n = np.cross(triangle[1] - triangle[0], triangle[2] - triangle[0])
    n = n / np.linalg.norm(n) * (thickness / 2)
    return np.vstack([triangle + n, triangle - n])


# ------------------------------------------------------------------ bones
def cylinder_mesh(around: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Open unit cylinder: radius 1, z from -1/2 to 1/2."""
    phi = np.linspace(0.0, 2 * math.pi, around, endpoint=False)
    ring = np.column_stack([np.cos(phi), np.sin(phi)])
    verts = np.vstack([np.column_stack([ring, np.full(around, -0.5)]),
                       np.column_stack([ring, np.full(around, 0.5)])])
    faces = []
    for j in range(around):
        a, b = j, (j + 1) % around
        faces += [(a, b, b + around), (a, b + around, a + around)]
    return verts, np.array(faces, dtype=np.uint32)


def sphere_mesh(rings: int = 8, around: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Unit UV sphere."""
    verts = [(0.0, 0.0, -1.0)]
    for i in range(1, rings):
        a = -math.pi / 2 + math.pi * i / rings
        for j in range(around):
            p = 2 * math.pi * j / around
            verts.append((math.cos(a) * math.cos(p), math.cos(a) * math.sin(p), math.sin(a)))
    verts.append((0.0, 0.0, 1.0))
    top = len(verts) - 1
    faces = [(0, 1 + (j + 1) % around, 1 + j) for j in range(around)]
    for i in range(rings - 2):
        for j in range(around):
            a, b = 1 + i * around + j, 1 + i * around + (j + 1) % around
            faces += [(a, b, b + around), (a, b + around, a + around)]
    last = 1 + (rings - 2) * around
    faces += [(last + j, last + (j + 1) % around, top) for j in range(around)]
    return np.array(verts), np.array(faces, dtype=np.uint32)


def capsule_mesh(radius: float, half_length: float) -> tuple[np.ndarray, np.ndarray]:
    """A capsule along z, centred: the unit cylinder and two unit spheres, scaled."""
    cv, cf = cylinder_mesh()
    sv, sf = sphere_mesh()
    parts = [(cv * [radius, radius, 2 * half_length], cf)] + \
        [(sv * radius + [0.0, 0.0, z], sf) for z in (-half_length, half_length)]
    verts, faces, n = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + n)
        n += len(v)
    return np.vstack(verts), np.vstack(faces).astype(np.uint32)
