"""Position Based Fluids' settings (flowsim_core.pbf): the `pbf_*` keys of the [water] table, read
when `water.method = "pbf"`. Their own module, so that the water's parameters (water_params) hold
them without importing PBF's step."""

from __future__ import annotations

from .params import Spec

PBF_SPECS = {
    "pbf_iterations": Spec("int", "1", "PBF: constraint iterations K per step", default=4, lo=1, hi=100),
    "pbf_relaxation": Spec("float", "1", "PBF: eps, as a fraction of D_rest (module docstring)", default=0.01, lo=0.0,
                           lo_open=True, hi=100.0),
    "pbf_scorr_k": Spec("float", "1", "PBF: artificial pressure k of s_corr (module docstring)", default=0.1, lo=0.0, hi=1.0),
    "pbf_unilateral": Spec("bool", "", "PBF: C = max(rho/rho0 - 1, 0), else the paper's C = rho/rho0 - 1",
                           default=True),
    "pbf_xsph": Spec("float", "1", "PBF: XSPH viscosity c, per reference clock (module docstring)", default=0.01, lo=0.0,
                     hi=1.0),
}
