"""Write flowsim's obstacle meshes into assets/meshes/ (run: python tools/make_meshes.py).

Extruded shapes (cylinder, U block, narrows, plate) span z in [-0.5, 0.5] along their extrusion
axis z, so their z = 0 section is the 2D shape exactly (MODEL.md "2D"). The rocks are for the 3D
stream, whose "up" is +y: each has a flat bottom at y = 0, its top near y = 0.8, centred in x, z.
Every mesh is checked to load through `flowsim_core.obstacles.load_mesh` and to be watertight.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from flowsim_core.obstacles import load_mesh

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "assets" / "meshes"


def extrude(poly: np.ndarray, tris: np.ndarray, z0: float = -0.5, z1: float = 0.5) -> trimesh.Trimesh:
    """Prism over a counter-clockwise polygon (P, 2) with the given cap triangulation (T, 3)."""
    p = len(poly)
    verts = np.vstack([np.c_[poly, np.full(p, z0)], np.c_[poly, np.full(p, z1)]])
    faces = [tris[:, ::-1], tris + p]  # bottom faces down, top faces up
    for i in range(p):
        j = (i + 1) % p
        faces.append([[i, j, j + p], [i, j + p, i + p]])
    mesh = trimesh.Trimesh(verts, np.vstack(faces), process=True)
    mesh.fix_normals()
    return mesh


def u_block() -> trimesh.Trimesh:
    """U (コ) shape: outer 1 x 1 centred at the origin, walls 0.2 thick, open side facing -x."""
    poly = np.array(
        [[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5], [-0.5, 0.3], [0.3, 0.3], [0.3, -0.3], [-0.5, -0.3]]
    )
    # three convex quads sharing whole edges (lower arm, back wall, upper arm): no T-junctions
    tris = np.array([[0, 1, 6], [0, 6, 7], [1, 2, 5], [1, 5, 6], [2, 3, 4], [2, 4, 5]])
    return extrude(poly, tris)


def narrows() -> trimesh.Trimesh:
    """Two blocks leaving a gap of 0.2 in a channel of width 1."""
    upper = trimesh.creation.box(bounds=[[-0.25, 0.1, -0.5], [0.25, 0.5, 0.5]])
    lower = trimesh.creation.box(bounds=[[-0.25, -0.5, -0.5], [0.25, -0.1, 0.5]])
    return trimesh.util.concatenate([upper, lower])


def rock(seed: int, subdivisions: int = 3, roughness: float = 0.18, stretch=(1.0, 1.0, 1.0)) -> trimesh.Trimesh:
    """A seeded, smoothly perturbed icosphere, about unit diameter, flat bottom at y = 0, top ~0.8."""
    rng = np.random.default_rng(seed)
    ico = trimesh.creation.icosphere(subdivisions=subdivisions)
    u = ico.vertices / np.linalg.norm(ico.vertices, axis=1, keepdims=True)
    r = np.ones(len(u))
    for freq in (1.5, 2.5, 4.0):  # a few random plane waves on the sphere: lumps, not spikes
        for _ in range(3):
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            r += roughness / freq * np.cos(freq * np.pi * (u @ d) + rng.uniform(0, 2 * np.pi))
    v = u * r[:, None] * np.asarray(stretch)
    # flat bottom: clamp the lowest fifth onto a plane (the surface stays star-shaped, so closed)
    cut = v[:, 1].min() + 0.2 * np.ptp(v[:, 1])
    v[:, 1] = np.maximum(v[:, 1], cut)
    v -= [0.5 * (v[:, 0].max() + v[:, 0].min()), cut, 0.5 * (v[:, 2].max() + v[:, 2].min())]
    v *= [1.0 / np.ptp(v[:, 0]), 0.8 / v[:, 1].max(), 1.0 / np.ptp(v[:, 2])]
    mesh = trimesh.Trimesh(v, ico.faces, process=True)
    mesh.fix_normals()
    return mesh


def build() -> dict[str, trimesh.Trimesh]:
    return {
        "cylinder.stl": trimesh.creation.cylinder(radius=0.5, height=1.0, sections=64),
        "u_block.obj": u_block(),
        "narrows.stl": narrows(),
        "rock.obj": rock(1),
        "rock2.ply": rock(2, stretch=(1.2, 0.9, 0.8)),
        "boulder.glb": rock(3, roughness=0.25, stretch=(1.0, 1.0, 1.3)),
        "plate.stl": trimesh.creation.box(extents=[0.02, 1.0, 1.0]),
        # a chimney stack 0.2 wide and 1 tall, its base at y = 0 (the smoke scenes' ground)
        "chimney.stl": trimesh.creation.box(
            extents=[0.2, 1.0, 1.0], transform=trimesh.transformations.translation_matrix([0.0, 0.5, 0.0])
        ),
        # the 3D smoke scenes' obstacles: a round stack 0.2 across and 1 tall along +y, base at y = 0,
        # and a ball of diameter 1
        "stack.stl": trimesh.creation.cylinder(
            radius=0.1, height=1.0, sections=48,
            transform=trimesh.transformations.translation_matrix([0.0, 0.5, 0.0])
            @ trimesh.transformations.rotation_matrix(-np.pi / 2, [1.0, 0.0, 0.0]),
        ),
        "ball.stl": trimesh.creation.icosphere(subdivisions=3, radius=0.5),
    }


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    for name, mesh in build().items():
        path = OUT / name
        mesh.export(path)
        back = load_mesh(path)
        assert back.is_watertight, f"{name} is not watertight"
        assert back.volume > 0, f"{name} is inside-out"
        lo, hi = back.bounds
        print(f"{name:12s} {len(back.faces):5d} faces  bounds {np.round(lo, 3)} .. {np.round(hi, 3)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
