"""Run a scene headless and plot a measure.

The 2D dam break (its draft quality level: Position Based Fluids, 800 particles) is stepped in
plain Python; after each step the surge front along the floor is measured and, at the end, plotted
against Martin & Moyce's 1952 experiment in the experiment's own units: Z = front / L against
T = t sqrt(2 g / L), for a column of width L = 0.1 m.

    python examples/01_run_headless.py --steps 60 --out surge.png
"""

import argparse
import math

import matplotlib

matplotlib.use("Agg")  # no window: the plot goes to a file
import matplotlib.pyplot as plt

from flowsim_core import Simulation, load_scene, martin_moyce, surge_front

L = 0.1  # m: the column's width (assets/scenes/dam-break-2d.toml)
G = 9.81  # m/s^2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60, help="steps to run (60 reach T = 3)")
    parser.add_argument("--out", default="surge.png", help="the PNG to write")
    args = parser.parse_args()

    sim = Simulation(load_scene("dam-break-2d", quality="draft"))
    T, Z = [], []
    for _ in range(args.steps):
        sim.step()
        T.append(sim.time * math.sqrt(2 * G / L))
        Z.append(surge_front(sim.water.positions, wall=0.0, axis=0) / L)

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(T, Z, label=f"flowsim, {len(sim.water.positions)} particles")
    for series in martin_moyce():
        ax.plot(series.T, series.Z, "o", ms=4, label=f"Martin & Moyce, {series.name}")
    ax.set_xlabel("T = t sqrt(2g/L)")
    ax.set_ylabel("Z = front / L")
    ax.legend()
    fig.savefig(args.out, dpi=100)
    print(f"t = {sim.time:.3f} s, Z = {Z[-1]:.3f}: wrote {args.out}")


if __name__ == "__main__":
    main()
