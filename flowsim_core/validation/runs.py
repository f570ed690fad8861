"""Runs that the measures share: a timed, guarded stepping loop, and eddy births that do not
depend on dt.

Cost (MODEL.md §4): wall seconds per simulated second, 1 / the real-time factor, of a run on one
core (the chart's workers run one numba thread each). Only `sim.step()` is timed, from the step
after `WARMUP_STEPS` (numba's kernels loaded and the first allocations made; a water scene's
settling, done when the Simulation is built, is not timed either), so what a measure computes on
the side (fronts, images) does not count. `cost` is timed by the stepping thread's CPU clock,
which is its wall time when it has a core to itself, and does not count the time it waits for one:
on a machine shared with other work (this one, 2 cores, ran at a load of 5 to 13 while the chart
was made) wall time swung up to 12x with the others' load, CPU time by a few per cent. `wall_cost`
is the wall clock's reading beside it. As `flowsim bench scenes` does, the timed steps are cut into
`WINDOWS` consecutive stretches and each cost is the median of theirs. The particle count beside it
is the mean over the timed steps, for every model the scene runs.

Eddy births. A scene's free eddies are born at random, a Poisson number per clock with mean
spawn_rate * dt / dt0, drawn from the simulation's random stream; at another dt the draws fall
differently, so two runs at different dt would see different eddies, and their difference would
measure luck, not dt. `BirthSchedule` draws the births once, as a Poisson process in continuous
time with the same rate, from a stream of its own: a run at any dt sees the same eddies, each
born at the first clock after its time with the age it would have had (so its strength is exact;
its centre has not drifted for that fraction of a clock). The scene runs with spawn_rate = 0 and
initial = 0 and the schedule adds those eddies; the simulation's own stream then only places
particles (smoke refills, fuel), which is the noise a twin run with another seed measures.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..eddies import _birth as _plane_birth
from ..guard import RUNAWAY_FACTOR, characteristic_speed, check_state
from ..ring_params import RingParams
from ..rings import _birth as _ring_birth
from ..scenes import Scene, load_scene
from ..simulation import Simulation
from ..water import SettleBlowup

WARMUP_STEPS = 3
WINDOWS = 5
EDDY_MODELS = ("smoke", "fire")


class Blowup(RuntimeError):
    """A run left the model's sound states (non-finite values or a runaway speed, flowsim_core.guard);
    `cost` is the run's cost up to then (TimedRun.cost)."""

    def __init__(self, message: str, cost: dict):
        super().__init__(message)
        self.cost = cost


def particle_count(sim: Simulation) -> int:
    return sum(len(m.positions) for m in (sim.water, sim.smoke, sim.fire) if m is not None)


def settled(scene: Scene, seed: int | None = None) -> Simulation:
    """Simulation(scene, seed), its water settled; water that blows up while settling is a Blowup
    (a result of the run: the chart's point failed), at no timed cost."""
    try:
        return Simulation(scene, seed)
    except SettleBlowup as exc:
        raise Blowup(str(exc), {"cost": math.nan, "wall_cost": math.nan, "particles": math.nan,
                                "timed_steps": 0}) from exc


class TimedRun:
    """Steps `sim`, timing only its steps after warm-up, checking the state after each step (the
    guard's test: a blow-up raises Blowup instead of feeding NaN to the kernels), and applying the
    birth schedules."""

    def __init__(self, sim: Simulation, schedules=(), warmup_steps: int = WARMUP_STEPS):
        self.sim = sim
        self.schedules = tuple(schedules)
        self.warmup_steps = warmup_steps
        self.speed_limit = RUNAWAY_FACTOR * characteristic_speed(sim.scene)
        self.walls: list[float] = []  # per timed step, wall s
        self.cpus: list[float] = []  # per timed step, CPU s of this thread
        self.steps: list[float] = []  # per timed step, simulated s
        self.count_sum = 0
        for schedule in self.schedules:
            schedule.start(sim)

    def step(self) -> None:
        sim = self.sim
        t0, c0 = time.perf_counter(), time.thread_time()
        sim.step()
        wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
        if sim.step_count > self.warmup_steps:
            self.walls.append(wall)
            self.cpus.append(cpu)
            self.steps.append(sim.dt)
            self.count_sum += particle_count(sim)
        for schedule in self.schedules:
            schedule.apply(sim)
        problem = check_state(sim, self.speed_limit)
        if problem is not None:
            raise Blowup(f"{problem[0]} at t = {sim.time:.4g} s: {problem[1]}", self.cost())

    def step_reading(self, t: float, read):
        """One step; where it reaches time t (from before it), `read()` of the state interpolated to
        t (lerp_at) between its values before and after the step, else None."""
        sim = self.sim
        before = (sim.time, read()) if t <= sim.time + sim.dt * (1 + 1e-3) else None
        self.step()
        return None if before is None else lerp_at(t, *before, sim.time, read())

    def until(self, t: float) -> None:
        """Step while the clock is short of t (to within a thousandth of a step)."""
        while self.sim.time < t - 1e-3 * self.sim.dt:
            self.step()

    def cost(self) -> dict:
        """{cost, wall_cost: s per simulated s (module docstring), particles: mean count, timed_steps}."""
        n = len(self.walls)
        if n == 0:
            return {"cost": math.nan, "wall_cost": math.nan, "particles": float(particle_count(self.sim)), "timed_steps": 0}
        cuts = np.linspace(0, n, min(WINDOWS, n) + 1).astype(int)
        steps = np.array(self.steps)

        def median_rate(seconds):
            seconds = np.array(seconds)
            return float(np.median([seconds[a:b].sum() / steps[a:b].sum() for a, b in zip(cuts[:-1], cuts[1:])]))

        return {"cost": median_rate(self.cpus), "wall_cost": median_rate(self.walls), "particles": self.count_sum / n,
                "timed_steps": n}


class BirthSchedule:
    """The births of one eddy field ([smoke.eddies] or [fire.eddies]: the plane's eddies, or a 3D scene's
    vortex rings), drawn once (module docstring).

    `params`: the field's EddyParams as the scene gives them (spawn_rate, initial); the run's own
    field must have both set to 0 (see `scheduled_scene`).
    """

    def __init__(self, model: str, params, duration: float, seed: int):
        self.model = model
        self.params = params
        rate = params.spawn_rate / params.reference_dt  # births per second
        times = np.zeros(0)
        if rate > 0:
            clock = np.random.default_rng([seed, EDDY_MODELS.index(model), 0])
            n = int(rate * duration + 10 * math.sqrt(rate * duration) + 10)
            times = np.cumsum(clock.exponential(1.0 / rate, n))
            times = times[times <= duration]
        self.times = times
        self.rng = np.random.default_rng([seed, EDDY_MODELS.index(model), 1])
        self.next = 0
        self.birth = _ring_birth if isinstance(params, RingParams) else _plane_birth  # a 3D scene's: rings

    def _field(self, sim):
        return getattr(sim, self.model).eddies

    def start(self, sim) -> None:
        """The scene's `initial` free eddies, at full strength, as init_eddies makes them."""
        p = self.params
        self.birth(self._field(sim), p, sim.scene.domain, self.rng, sim.obstacles, p.initial, age=p.growth_time)

    def apply(self, sim) -> None:
        """Every birth due by now, each with the age it has had since its time."""
        field = self._field(sim)
        while self.next < len(self.times) and self.times[self.next] <= sim.time + 1e-12:
            age = max(sim.time - float(self.times[self.next]), 0.0)
            self.birth(field, self.params, sim.scene.domain, self.rng, sim.obstacles, 1, age=age)
            self.next += 1


def scheduled_scene(scene_name: str, overrides, duration: float, birth_seed: int) -> tuple[Scene, list[BirthSchedule]]:
    """The scene with its eddy births taken over by schedules (module docstring)."""
    scene = load_scene(scene_name, list(overrides))
    models = [m for m in EDDY_MODELS if m in scene.models_params]
    schedules = [BirthSchedule(m, scene.models_params[m].eddies, duration, birth_seed) for m in models]
    quiet = [f"{m}.eddies.{key}=0" for m in models for key in ("spawn_rate", "initial")]
    return scene.with_overrides(quiet), schedules


def lerp_at(t: float, t0: float, a0: np.ndarray, t1: float, a1: np.ndarray) -> np.ndarray:
    """a at time t, linear between (t0, a0) and (t1, a1): a field read between two clocks, so that
    runs at different dt compare at the same time (the error of reading at the nearest clock is
    O(dt), which would hide the method's own order)."""
    if t1 <= t0:
        return a1
    w = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
    return (1.0 - w) * a0 + w * a1
