"""Build a scene in Python, with no TOML file.

A scene is its tables: the same nested dict a scene file parses to (`[scene]`, `[domain]`,
`[water]` with its `[[water.block]]` and `[[water.emitter]]` arrays), checked by the same rules
(units, types, ranges) by `scene_from_tables`. Here: a pool at the bottom of a tank and a jet of
water fed in from the left wall, with Position Based Fluids (the dam break's draft settings).

    python examples/02_scene_in_python.py --steps 200 --out pool.json
"""

import argparse
import json

import numpy as np

from flowsim_core import Simulation, scene_from_tables

TABLES = {
    "scene": {"name": "jet-into-a-pool", "dimension": 2, "models": ["water"]},
    "domain": {"lower": [0.0, 0.0], "upper": [0.4, 0.3]},  # m: walls all round
    "water": {
        "method": "pbf", "spacing": 0.005, "radius": 0.015,  # m: h and R = 3 h
        "alpha": 0.12, "gravity": [0.0, -9.81],  # m^3/s^2 (read by the paper's model only), m/s^2
        "pbf_iterations": 3, "pbf_xsph": 0.3,
        "dt": 0.0035, "reference_dt": 0.0035,  # s
        "budget": 3000,  # particles
        "block": [{"lower": [0.0, 0.0], "upper": [0.4, 0.04]}],  # m: the pool, 640 particles
        "emitter": [{"lower": [0.0, 0.15], "upper": [0.02, 0.17], "velocity": [1.0, 0.3]}],  # m, m/s
    },
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="steps to run (0.7 s)")
    parser.add_argument("--out", default="pool.json", help="the JSON of measures to write")
    args = parser.parse_args()

    scene = scene_from_tables(TABLES)  # a ParamError names any value out of its range
    sim = Simulation(scene)
    rows = []
    for k in range(1, args.steps + 1):
        sim.step()
        if k % 10 == 0 or k == args.steps:
            x, v = sim.water.positions, sim.water.velocities
            rows.append({"t": sim.time, "particles": len(x), "mean_height": float(np.mean(x[:, 1])),
                         "top_speed": float(np.max(np.linalg.norm(v, axis=1)))})
    with open(args.out, "w") as f:
        json.dump({"scene": scene.name, "dt": sim.dt, "frames": rows}, f, indent=1)
    last = rows[-1]
    print(f"t = {last['t']:.3f} s: {last['particles']} particles, mean height {last['mean_height']:.4f} m, "
          f"top speed {last['top_speed']:.3f} m/s: wrote {args.out}")


if __name__ == "__main__":
    main()
