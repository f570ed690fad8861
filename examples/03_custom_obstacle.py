"""A custom obstacle from your own mesh.

A triangular prism (a wedge pointing upstream) is built vertex by vertex with trimesh, saved as an
STL file, and set as the obstacle of the 2D channel (its draft quality level) in place of the
cylinder: a scene's `[[obstacle]]` table names any mesh file. A 2D scene uses the mesh's z = 0
section. The water parts round the wedge; the plot shows the particles after the run.

    python examples/03_custom_obstacle.py --steps 150 --out wedge.png
"""

import argparse
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no window: the plot goes to a file
import matplotlib.pyplot as plt
import numpy as np
import trimesh

from flowsim_core import Simulation, load_mesh, load_scene, scene_from_tables


def wedge(length: float = 0.4, width: float = 0.3, depth: float = 1.0) -> trimesh.Trimesh:
    """A prism along z whose section is a triangle with its tip at x = 0, pointing to -x (m)."""
    tri = np.array([[0.0, 0.0], [length, width / 2], [length, -width / 2]])
    vertices = np.vstack([np.column_stack([tri, np.full(3, z)]) for z in (-depth / 2, depth / 2)])
    faces = [[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]]
    mesh = trimesh.Trimesh(vertices, faces)
    mesh.fix_normals()  # outward normals, whatever order the faces were listed in
    return mesh


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=150, help="steps to run (1.35 s)")
    parser.add_argument("--out", default="wedge.png", help="the PNG to write")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "wedge.stl"
        wedge().export(path)
        mesh = load_mesh(path)  # the checks a scene's mesh goes through (MeshError if it fails them)
        print(f"the wedge: {len(mesh.faces)} faces, watertight: {mesh.is_watertight}")
        tables = dict(load_scene("channel-circle", quality="draft").raw)  # the scene's own tables...
        tables["obstacle"] = [{"mesh": str(path), "translate": [0.8, 0.0]}]  # ...with our obstacle
        sim = Simulation(scene_from_tables(tables))  # the mesh is read here, into a distance grid
    for _ in range(args.steps):
        sim.step()
    x = sim.water.positions
    inside = int(np.sum(sim.obstacles.signed_distance(x) < 0))  # rule (d): none should be

    fig, ax = plt.subplots(figsize=(9, 3))
    ax.scatter(x[:, 0], x[:, 1], s=1, c=np.linalg.norm(sim.water.velocities, axis=1), cmap="viridis")
    ax.fill([0.8, 1.2, 1.2], [0.0, 0.15, -0.15], color="grey")
    ax.set_aspect("equal")
    ax.set_title(f"t = {sim.time:.2f} s: {len(x)} particles, {inside} inside the wedge")
    fig.savefig(args.out, dpi=100, bbox_inches="tight")
    print(f"t = {sim.time:.3f} s, {len(x)} particles, {inside} inside the wedge: wrote {args.out}")


if __name__ == "__main__":
    main()
