"""Sweep a parameter over a pool of processes (or a Dask cluster).

Each point of the sweep is the 2D dam break (draft: Position Based Fluids) run with one value of
XSPH's c, `water.pbf_xsph` (the velocity smoothing per step); its measure is the surge front
Z = front / L at the end. The points run in parallel, one process each: a
`concurrent.futures.ProcessPoolExecutor`, or with `--dask` a Dask `LocalCluster` (when the
`distributed` package is installed; pass its scheduler's address instead to use a real cluster).

    python examples/04_parameter_sweep.py --steps 60 --values 0.05,0.3,0.6 --out sweep.csv
"""

import argparse
import csv
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numba

from flowsim_core import Simulation, load_scene, surge_front

L = 0.1  # m: the column's width


def run_point(xsph: float, steps: int) -> dict:
    """One point: a fresh process-safe run, returning plain numbers."""
    numba.set_num_threads(1)  # a core per point, not every core for each of them
    sim = Simulation(load_scene("dam-break-2d", [f"water.pbf_xsph={xsph}"], quality="draft"))
    for _ in range(steps):
        sim.step()
    return {"pbf_xsph": xsph, "t": sim.time, "Z": surge_front(sim.water.positions) / L}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60, help="steps per point (60 reach T = 3)")
    parser.add_argument("--values", default="0.05,0.3,0.6", help="the values of water.pbf_xsph, comma separated")
    parser.add_argument("--workers", type=int, default=2, help="processes")
    parser.add_argument("--dask", nargs="?", const="local", default=None, metavar="tcp://HOST:PORT",
                        help="run on Dask: a LocalCluster, or the scheduler at this address")
    parser.add_argument("--out", default="sweep.csv", help="the CSV to write")
    args = parser.parse_args()
    values = [float(v) for v in args.values.split(",")]
    steps = [args.steps] * len(values)

    if args.dask is None:
        # spawn, not fork: a forked child of a process that has run numba's threads can abort
        with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            rows = list(pool.map(run_point, values, steps))
    else:
        from distributed import Client, LocalCluster  # pip install distributed

        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1) if args.dask == "local" else args.dask
        with Client(cluster) as client:
            rows = client.gather(client.map(run_point, values, steps))
        if args.dask == "local":
            cluster.close()

    with open(args.out, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["pbf_xsph", "t", "Z"])
        writer.writeheader()
        writer.writerows(rows)
    for row in rows:
        print(f"water.pbf_xsph = {row['pbf_xsph']:<5g} Z({row['t']:.3f} s) = {row['Z']:.3f}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
