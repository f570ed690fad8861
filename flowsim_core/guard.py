"""The step guard: a step that goes wrong is rolled back, and the setting that caused it is named.

A step has gone wrong when it leaves a non-finite value (nan, inf) in any model's state, raises,
or runs away: some speed exceeds RUNAWAY_FACTOR times the scene's characteristic speed U, the
water's mean kinetic energy per unit mass exceeds ENERGY_FACTOR times the most its scene can free
(stability.specific_energy_bound: water that "boils" at a few times its bound while each particle
stays under the speed limit), or some particle moved too far for the obstacles to trace its path
(`ObstacleSet.lost`; the collision put it back at rest, so its own state reads sound). U
(stability.characteristic_speed) is the largest of the speeds the scene itself sets (emitter and
block velocities, wind, fire particles' emit velocity, eddies' rim speed omega_max * radius_max)
and the free-fall speed sqrt(|g| H) over the domain's height H along gravity (likewise sqrt(b H)
for a buoyancy b); a scene with none of them falls back to its smallest extent per second. Behavioural models have no CFL
condition to check beforehand, so the guard checks the outcome instead.

On a bad step the simulation is restored to the last good snapshot (`Simulation.snapshot`), and
the last parameter changed through `Guard.set_param` is put back to its previous value: that
change is the likeliest cause, and keeping it would only fail again. If nothing was changed the
event says so and `GuardEvent.reverted` is False; a caller that keeps stepping would then repeat
the same failure (the restored state and random stream are identical), so it should pause.

No viser and no threads here: the viewer drives a Guard from its simulation thread, the tests drive
one directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .domain import in_box
from .jit import JIT
from .models import MODELS
from .params import ParamError
from .stability import ENERGY_FACTOR, characteristic_speed, specific_energy_bound

RUNAWAY_FACTOR = 50.0  # speeds above this many times the scene's characteristic speed run away

# Per model (the registry's state_arrays): the state arrays that must stay finite. Its speed arrays
# (`velocities`, smoke's `velocity`) are also checked for runaway speeds. Smoke's velocity is not a
# state array: it is NaN by design for a particle that has not moved yet (its positions still
# catch a blow-up).
STATE_ARRAYS = {entry.name: entry.state_arrays for entry in MODELS}
SPEED_ARRAYS = {entry.name: entry.speed_arrays for entry in MODELS}
# Every model that has an eddy field (smoke's [smoke.eddies], fire's [fire.eddies]; the flame has
# both) holds it as `state.eddies`; the arrays its class names in FINITE must stay finite (the
# plane's eddies' centres, 3D rings' nodes, ...). An eddy field stores no velocity: a runaway in it
# shows as one in the particles it moves.


@dataclass(frozen=True)
class Change:
    """One parameter change made through the guard: `key` went from `previous` to `value`."""

    key: str
    value: object
    previous: object
    step: int


@dataclass(frozen=True)
class GuardEvent:
    """A rolled-back step. `reason` is "non-finite", "runaway" or "error"; `detail` says where;
    `cause` is the change blamed (None: nothing had changed); `reverted` says whether that change
    was undone; `message` is one line for people."""

    step: int
    time: float
    reason: str
    detail: str
    cause: Change | None
    reverted: bool
    message: str


def lookup_param(scene, key: str):
    """The checked value of a dotted scene parameter (`water.alpha`, `smoke.eddies.decay`), or
    None where the scene has no such parameter. Defaults count: they are what the models use."""
    parts = key.split(".")
    if parts[0] == "scene":  # the [scene] table: scene.dt of a scene without water
        return getattr(scene, parts[1], None) if len(parts) == 2 else None
    entry = next((e for e in MODELS if e.name == parts[0]), None)
    node = entry.params_of(scene) if entry is not None else scene.models_params.get(parts[0])
    for part in parts[1:]:
        if node is None:
            return None
        node = node.get(part) if isinstance(node, dict) else getattr(node, part, None)
    return node


def model_states(sim):
    """(name, state, arrays to keep finite) for each model state the simulation holds (None ones
    left out), each followed by its eddy field, if it has one ("smoke.eddies", "fire.eddies")."""
    for name, arrays in STATE_ARRAYS.items():
        state = getattr(sim, name, None)
        if state is None:
            continue
        yield name, state, arrays
        eddies = getattr(state, "eddies", None)
        if eddies is not None:
            yield f"{name}.eddies", eddies, type(eddies).FINITE


def lost_paths(sim) -> int:
    """Particles whose path the obstacles could not trace so far (ObstacleSet.lost): each was put
    back where its step began, at rest, so its own state reads sound; a step that adds one ran away."""
    return int(getattr(getattr(sim, "obstacles", None), "lost", 0))


def check_state(sim, speed_limit: float, lost_before: int | None = None,
                energy_factor: float = ENERGY_FACTOR) -> tuple[str, str] | None:
    """(reason, detail) for the first problem in the simulation's state, or None if it is sound.
    `lost_before`: lost_paths(sim) before the step (None: not checked); `energy_factor`: the water's
    mean kinetic energy may reach this many times stability.specific_energy_bound (inf: not checked)."""
    if lost_before is not None and lost_paths(sim) > lost_before:
        return "runaway", f"{lost_paths(sim) - lost_before} particles moved too far to trace against the obstacles"
    for name, state, arrays in model_states(sim):
        for field in arrays:
            arr = getattr(state, field, None)
            if not isinstance(arr, np.ndarray) or arr.size == 0 or arr.dtype.kind not in "fc":
                continue
            if not _all_finite(np.ascontiguousarray(arr).reshape(-1)):
                bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
                return "non-finite", f"{name}.{field} has {bad} non-finite values"
        for field in SPEED_ARRAYS.get(name, ()):
            v = getattr(state, field, None)
            if isinstance(v, np.ndarray) and v.ndim == 2 and len(v) and v.dtype.kind == "f":
                top = float(np.sqrt(_max_square(v)))  # inf when too big to square: a runaway too
                if top > speed_limit:
                    return "runaway", f"{name} speed {top:.3g} m/s is over the limit {speed_limit:.3g} m/s"
    return _overheated(sim, energy_factor)


_last_bound: list = [None, None, 0.0]  # [scene, the obstacles' key, its bound]: the guard asks every step


def energy_bound(sim) -> float:
    """stability.specific_energy_bound of the simulation's scene, with its obstacles as they stand:
    computed again only when the scene (frozen: a change is a new object) or the obstacles change."""
    obstacles = getattr(sim, "obstacles", None)
    key = None if obstacles is None else obstacles.key()
    scene, last_key, bound = _last_bound
    if scene is not sim.scene or last_key != key:
        bound = specific_energy_bound(sim.scene, obstacles)
        _last_bound[:] = [sim.scene, key, bound]
    return bound


def energy_ratio(sim) -> float:
    """The water's mean kinetic energy per unit mass, sum |v|^2 / (2 N), over the most its scene can
    free (stability.specific_energy_bound, with the obstacles as they stand); 0 without water, inf
    if it overflows. Particles inside an emitter's zone are left out: the emitter sets their
    velocity (its inflow's energy is in the bound), and PBF, which reads velocity off the move,
    shows the wall's push on a fresh layer within the skin as a one-step kick (9 m/s for a 1 m/s
    inflow at dt = 2 ms in inflow-both-sides) that is no energy of the flow's."""
    water, bound = sim.water, energy_bound(sim)
    if water is None or not len(water.velocities) or not bound > 0:
        return 0.0
    emitters = sim.scene.water.emitters
    dim = water.positions.shape[1]
    lower = np.array([e.lower for e in emitters], dtype=np.float64).reshape(-1, dim)
    upper = np.array([e.upper for e in emitters], dtype=np.float64).reshape(-1, dim)
    total, n = _square_sum_outside(water.velocities, water.positions, lower, upper)
    if not n:
        return 0.0
    mean = 0.5 * total / n
    return mean / bound if np.isfinite(mean) else float("inf")


# One pass each over the state, without temporaries: the guard runs after every step the viewer
# takes, and numpy's isfinite / einsum / masks cost a third of a small 2D step


@numba.njit(**JIT)
def _all_finite(a):
    for k in range(a.shape[0]):
        if not np.isfinite(a[k]):
            return False
    return True


@numba.njit(**JIT)
def _max_square(v):
    """max_i |v_i|^2 over the rows that are not NaN (smoke not moved yet); inf past float64."""
    top = 0.0
    for i in range(v.shape[0]):
        sq = 0.0
        for d in range(v.shape[1]):
            sq += v[i, d] * v[i, d]
        if sq > top:  # False for NaN
            top = sq
    return top


@numba.njit(**JIT)
def _square_sum_outside(v, x, lower, upper):
    """(sum |v_i|^2, count) over the particles in none of the boxes (faces included)."""
    total = 0.0
    n = 0
    for i in range(v.shape[0]):
        held = False
        for b in range(lower.shape[0]):
            if in_box(x, i, lower[b], upper[b]):
                held = True
                break
        if not held:
            for d in range(v.shape[1]):
                total += v[i, d] * v[i, d]
            n += 1
    return total, n


def _overheated(sim, energy_factor: float) -> tuple[str, str] | None:
    # ENERGY_FACTOR = 2: the bound is all the energy the scene could ever give its water, so a sound
    # run stays under 1 (the stability maps' safe region: under 0.7; a stable run's O(dt) energy
    # error adds little), while a blow-up grows geometrically past it; the maps call a run past 2x
    # blown up, and the guard rolls back at the same line
    if not energy_factor < float("inf"):
        return None
    ratio = energy_ratio(sim)
    if ratio > energy_factor:
        bound = energy_bound(sim)
        return "runaway", (f"water's mean kinetic energy {ratio * bound:.3g} J/kg is {ratio:.3g}x the most the scene "
                           f"can free ({bound:.3g} J/kg), over the limit of {energy_factor:g}x")
    return None


class Guard:
    """Steps a Simulation, rolling back any step that goes wrong (module docstring).

    `every`: steps between snapshots of the last good state (1: every step; a larger value costs
    less copying and rolls back further). Parameter changes should go through `set_param` so that
    the guard knows what to blame.
    """

    def __init__(self, sim, factor: float = RUNAWAY_FACTOR, every: int = 1, energy_factor: float = ENERGY_FACTOR):
        if not (factor > 0 and energy_factor > 0):
            raise ValueError(f"factor and energy_factor must be positive, got {factor} and {energy_factor}")
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.sim = sim
        self.factor = float(factor)
        self.energy_factor = float(energy_factor)
        self.every = int(every)
        self.last_change: Change | None = None
        self.events: list[GuardEvent] = []
        self._good = sim.snapshot()
        self._speed_of, self._speed = None, 0.0  # speed_limit's: the scene it was last found for, and the limit

    @property
    def speed_limit(self) -> float:
        """m/s, from the scene's current parameters: found again only for a new scene (a Scene is
        frozen, and a setting changed makes a new one), since walking its parameters every step
        cost flame-3d 6 % of its step."""
        scene = self.sim.scene
        if self._speed_of is not scene:
            self._speed_of, self._speed = scene, self.factor * characteristic_speed(scene)
        return self._speed

    def reset(self) -> None:
        """Reset the simulation; the fresh state is the new last good one."""
        self.sim.reset()
        self.mark_good()
        self.last_change = None

    def mark_good(self) -> None:
        """Take the current state as the last good one (after a reset or a restore by the caller)."""
        self._good = self.sim.snapshot()

    def set_param(self, key: str, value) -> Change:
        """`sim.set_param`, remembered as the latest change. Raises ParamError (and changes
        nothing) on a bad value."""
        previous = lookup_param(self.sim.scene, key)
        self.sim.set_param(key, value)
        self.last_change = Change(key, value, previous, self.sim.step_count)
        return self.last_change

    def step(self) -> GuardEvent | None:
        """One step; None if it went well, else the event (the state is then rolled back)."""
        sim = self.sim
        lost = lost_paths(sim)
        try:
            sim.step()
            problem = check_state(sim, self.speed_limit, lost, self.energy_factor)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:  # a model that raises mid-step leaves its state half-done
            problem = ("error", f"the step raised {type(exc).__name__}: {' '.join(str(exc).split())}"[:300])
        if problem is None:
            if sim.step_count % self.every == 0:
                self._good = sim.snapshot()
            return None
        return self._roll_back(*problem)

    def _roll_back(self, reason: str, detail: str) -> GuardEvent:
        sim = self.sim
        failed_at = sim.step_count
        sim.restore(self._good)
        cause, reverted = self.last_change, False
        if cause is not None and cause.previous is not None:
            try:
                sim.set_param(cause.key, cause.previous)
                reverted = True
            except ParamError:
                reverted = False
        self.last_change = None
        what = {"non-finite": "produced non-finite values", "runaway": "ran away",
                "error": "failed"}[reason]
        if cause is None:
            blame = "no setting had been changed, so the scene itself is unstable"
        elif reverted:
            blame = f"caused by {cause.key} = {_show(cause.value)}; put back to {_show(cause.previous)}"
        else:
            blame = f"after {cause.key} = {_show(cause.value)}, which could not be put back"
        message = f"step {failed_at} {what} ({detail}); rolled back to step {sim.step_count}: {blame}"
        event = GuardEvent(failed_at, sim.time, reason, detail, cause, reverted, message)
        self.events.append(event)
        return event


def _show(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (tuple, list, np.ndarray)):
        return "[" + ", ".join(_show(float(v)) for v in value) + "]"
    return str(value)
