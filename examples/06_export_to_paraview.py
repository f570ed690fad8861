"""Export a run to ParaView (and Blender).

A run of the 3D dam break (draft) is saved as an .npz by `flowsim run`, then exported with
`export_run` (what `flowsim export` calls): one VTU point cloud per saved frame, the water's
velocity and id as point data, and `water.pvd`, the time series ParaView opens (File > Open >
water.pvd, then Apply; colour by velocity, or a Point Gaussian representation for spheres).
`--format ply` writes point clouds for Blender instead, `--format csv` the measures.

    python examples/06_export_to_paraview.py --steps 40 --out dam-break-vtu
"""

import argparse
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from flowsim_app.export import export_run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40, help="steps to run (a frame every --every)")
    parser.add_argument("--every", type=int, default=10, help="steps between saved frames")
    parser.add_argument("--scene", default="dam-break-3d", help="the scene to run")
    parser.add_argument("--format", default="vtu", choices=["vtu", "ply", "csv"])
    parser.add_argument("--out", default="dam-break-vtu", help="the folder to write")
    args = parser.parse_args()

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    run = out / "run.npz"
    subprocess.run([sys.executable, "-m", "flowsim_app.cli", "run", args.scene, "--quality", "draft",
                    "--steps", str(args.steps), "--every", str(args.every), "--out", str(run), "--quiet"],
                   check=True)
    written = export_run(run, args.format, out, force=True)  # force: a second run replaces the files
    print(f"wrote {len(written)} files to {out}")
    for pvd in sorted(out.glob("*.pvd")):
        frames = ET.parse(pvd).getroot().iter("DataSet")
        times = [float(d.get("timestep")) for d in frames]
        print(f"  {pvd.name}: {len(times)} frames, t = {times[0]:g} .. {times[-1]:g} s: open it in ParaView")


if __name__ == "__main__":
    main()
