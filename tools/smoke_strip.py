"""A strip of density frames from a `flowsim run` file, for docs/MODEL.md (docs/<scene>_strip.png).

    flowsim run chimney --steps 2000 --out c.npz && python tools/smoke_strip.py c.npz docs/chimney_strip.png

Frames are coloured by flowsim_core.density.colormap with one vmax for the whole strip (the 99.5 %
quantile of all frames' densities), and the eddies of each frame drawn as circles: anticlockwise
red, clockwise blue (as in the viewer), fixed ones hatched as in the paper's figures.
"""

from __future__ import annotations

import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from flowsim_core.density import colormap


def main(path: str, out: str, n: int = 5) -> None:
    d = np.load(path)
    params = json.loads(str(d["params"]))
    lo, hi = params["domain"]["lower"], params["domain"]["upper"]
    frames = np.linspace(len(d["t"]) // n, len(d["t"]) - 1, n).astype(int)
    vmax = float(np.quantile(d["density"][frames], 0.995)) or 1.0
    eddies = np.split(d["eddies"], np.cumsum(d["eddy_counts"])[:-1]) if "eddies" in d.files else None
    aspect = (hi[1] - lo[1]) / (hi[0] - lo[0])
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.2 * aspect + 0.4))
    for ax, k in zip(axes, frames):
        ax.imshow(colormap(d["density"][k], vmax), extent=(lo[0], hi[0], lo[1], hi[1]))
        if eddies is not None:
            for cx, cy, a, omega, fixed in eddies[k]:
                ax.add_patch(Circle((cx, cy), a, fill=False, lw=0.6, color="tab:red" if omega > 0 else "tab:blue",
                                    hatch="////" if fixed else None))
        ax.set_title(f"t = {d['t'][k]:.1f} s", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(params["scene"], fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
