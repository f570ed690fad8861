"""What the viewer's OpenMP wait policy costs a step: numba's parallel kernels wake the thread team
for every launch, and with OMP_WAIT_POLICY=PASSIVE (the viewer's, flowsim_app/viewer/__init__.py)
its threads sleep between launches, so each launch waits for a sleeping core to wake.

For each policy, in a child process of its own (OpenMP reads the policy once, at its first kernel):
  - one small parallel kernel launched back to back, and after 1 ms of the caller's own work;
  - `--scene`'s steps through the viewer's Guard at `--quality`, from 3 simulated s: the median ms.

    python -m tools.omp_wait [--scene channel-circle] [--quality balanced]     # about half a minute
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

POLICIES = {"spinning (OpenMP's default)": None, "PASSIVE (the viewer's)": "PASSIVE"}


def measure(scene: str, quality: str) -> dict:
    import numba
    import numpy as np

    from flowsim_core import Guard, Simulation, load_scene

    @numba.njit(parallel=True)
    def touch(a):
        for i in numba.prange(a.shape[0]):
            a[i] += 1.0

    a = np.zeros(2048)
    touch(a)
    launch = {}
    for gap in (0.0, 1e-3):
        ts = []
        for _ in range(300):
            end = time.perf_counter() + gap
            while time.perf_counter() < end:  # the caller's own work between launches
                pass
            t0 = time.perf_counter()
            touch(a)
            ts.append(time.perf_counter() - t0)
        launch[gap] = 1e6 * float(np.median(ts))
    sim = Simulation(load_scene(scene, quality=quality), seed=1)
    guard = Guard(sim)
    while sim.time < 3.0:
        guard.step()
    steps = []
    for _ in range(300):
        t0 = time.perf_counter()
        guard.step()
        steps.append(time.perf_counter() - t0)
    return {"launch_us": launch[0.0], "launch_after_gap_us": launch[1e-3], "step_ms": 1e3 * float(np.median(steps))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="channel-circle")
    ap.add_argument("--quality", default="balanced")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure(args.scene, args.quality)))
        return
    print(f"{args.scene} at {args.quality}: a parallel kernel's launch (back to back; after 1 ms of other work), "
          "and the median step through the Guard")
    for label, policy in POLICIES.items():
        env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
        if policy:
            env["OMP_WAIT_POLICY"] = policy
        out = subprocess.run([sys.executable, "-m", "tools.omp_wait", "--child", "--scene", args.scene,
                              "--quality", args.quality], env=env, capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"  {label:>28}: launch {r['launch_us']:.0f} us; {r['launch_after_gap_us']:.0f} us; "
              f"step {r['step_ms']:.2f} ms")


if __name__ == "__main__":
    main()
