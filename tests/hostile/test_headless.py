"""The headless command against hostile input (docs/security.md).

Every case runs the real command line in a child process with a wall-clock timeout and an
address-space cap (RLIMIT_AS), so a hang fails by its timeout and a runaway allocation by a
MemoryError, instead of taking the machine with it. Each refusal must exit 2 with exactly one line
on stderr, naming the setting, and no traceback.

The broad matrix (every numeric flag and many `--set` keys given NaN, inf, huge, negative, wrong
types, wrong lengths, long strings; scene and mesh paths that are folders, pipes, devices, binary
or huge files) runs through `cli_driver.py`: one child, one start-up, one JSON line per case.
"""

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

DRIVER = Path(__file__).with_name("cli_driver.py")
CHILD_MEMORY = 3 << 30  # bytes of address space: a run of a shipped scene peaks under 1 GiB
REFUSAL_TIMEOUT = 90  # s: a refusal comes before any kernel runs, in the seconds the imports take
DIGITS = "9" * 10_000


def _cap_memory():
    resource.setrlimit(resource.RLIMIT_AS, (CHILD_MEMORY, CHILD_MEMORY))


def child(argv, timeout=REFUSAL_TIMEOUT, stdin=None):
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, preexec_fn=_cap_memory, input=stdin)


def flowsim(*args, timeout=REFUSAL_TIMEOUT):
    return child([sys.executable, "-m", "flowsim_app.cli", *args], timeout=timeout)


def assert_refused(code: int, stderr: str, *needles: str) -> str:
    err = stderr.strip()
    assert code == 2, f"exit {code}: {err[-3000:]}"
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err[-3000:]
    assert err.startswith("flowsim: error: ") and len(err) < 600, err[:600]
    for needle in needles:
        assert needle in err, err
    return err


# ------------------------------------------------------------------------------------------------
# item 1: a step that never ends (before: `flowsim run` looped for ever in the collision tracing)


@pytest.mark.parametrize(
    "scene, override, key",
    [
        ("channel-circle", "water.gravity=[1e300, 0]", "water.gravity"),
        ("channel-circle", "water.gravity=[1e308, 0]", "water.gravity"),
        ("channel-circle", "water.emitter.0.velocity=[1e300, 0]", "water.emitter[0].velocity"),
        ("channel-circle", "water.block.0.velocity=[1e300, 0]", "water.block[0].velocity"),
        ("smoke-obstacle", "smoke.eddies.wind=[1e300, 0]", "smoke.eddies.wind"),
    ],
)
def test_a_setting_that_hung_the_step_is_refused_by_name(tmp_path, scene, override, key):
    out = tmp_path / "x.npz"
    result = flowsim("run", scene, "--steps", "3", "--set", override, "--out", str(out), "--quiet")
    assert_refused(result.returncode, result.stderr, f"flowsim: error: {key}: ", "out of range")
    assert not out.exists()


def test_a_legal_but_violent_setting_stops_the_run_in_one_line(tmp_path):
    # alpha at its bound: every particle is thrown at ~1e7 m/s in the first step (before: exit 0,
    # and a run file of particles thousands of domains away)
    out = tmp_path / "x.npz"
    result = flowsim("run", "channel-circle", "--steps", "3", "--set", "water.alpha=1e6", "--out", str(out), "--quiet",
                     timeout=300)
    assert_refused(result.returncode, result.stderr, "step 1 ran away", "nothing was written")
    assert not out.exists() and not list(tmp_path.iterdir())


def test_water_that_blows_up_while_settling_stops_the_run_in_one_line(tmp_path):
    # dt at 3.6x the 3D dam break's, past rule (a)'s bound: the settling behind the gate blows up
    # before t = 0 (before: a traceback from the cell grid, "particle positions are not finite")
    out = tmp_path / "x.npz"
    result = flowsim("run", "dam-break-3d", "--set", "water.dt=0.000888", "--out", str(out), "--quiet", timeout=300)
    assert_refused(result.returncode, result.stderr, "blew up while settling", "dt = 0.000888 s")
    assert not out.exists() and not list(tmp_path.iterdir())


GUARD = """
import numpy as np
from flowsim_core.guard import Guard
from flowsim_core.scenes import load_scene
from flowsim_core.simulation import Simulation

sim = Simulation(load_scene("channel-circle", ["water.budget=9000"]), seed=1)
alpha = sim.scene.water.alpha
guard = Guard(sim)
assert guard.step() is None
good = sim.water.positions.copy(), sim.water.velocities.copy()
# what no setting can reach any more, poked into the state: a velocity whose path overflows (the
# collision puts the particles it reaches back at rest, so it is their lost paths that tell)
sim.water.velocities[0] = [1e300, 0.0]
event = guard.step()
assert event is not None and event.reason in ("non-finite", "runaway"), event
assert sim.step_count == 1
np.testing.assert_array_equal(sim.water.positions, good[0])
np.testing.assert_array_equal(sim.water.velocities, good[1])
# a legal but violent setting: rolled back, and the setting put back
event = (guard.set_param("water.alpha", 1e6), guard.step())[1]
assert event is not None and event.reason in ("non-finite", "runaway") and event.reverted, event
assert sim.scene.water.alpha == alpha and guard.step() is None
print("ok")
"""


def test_the_guard_still_rolls_back_what_gets_through():
    # before: the poked step never returned (the tracing loop); now it ends and the guard rolls it back
    result = child([sys.executable, "-c", GUARD], timeout=300)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr[-3000:]


# ------------------------------------------------------------------------------------------------
# item 12: the headless command's holes, and the others found past them


def test_out_in_a_missing_folder_or_a_folder_is_refused(tmp_path):
    result = flowsim("run", "narrows", "--steps", "1", "--out", str(tmp_path / "missing" / "x.npz"))
    assert_refused(result.returncode, result.stderr, "--out: the folder", "does not exist")
    result = flowsim("run", "narrows", "--steps", "1", "--out", str(tmp_path))
    assert_refused(result.returncode, result.stderr, "--out: ", "is a folder")


def test_a_ten_thousand_digit_integer_is_refused():
    result = flowsim("run", "narrows", "--set", f"water.budget={DIGITS}", "--out", "x.npz")
    assert_refused(result.returncode, result.stderr, "--set water.budget: ", "more than 4300 digits")


def test_a_block_a_thousand_times_the_domain_is_refused_before_it_is_built():
    # before: the lattice was a Python list of 2.4e9 tuples (3000 m x 500.5 m at h = 0.025 m); under the
    # 3 GiB cap, a MemoryError
    result = flowsim("run", "channel-circle", "--set", "water.block.0.upper=[3000, 500]", "--out", "x.npz")
    assert_refused(result.returncode, result.stderr, "water.block: ", "2.402e+09 points", "water.budget = 7700")


def test_a_scene_that_is_a_pipe_is_refused_not_read(tmp_path):
    pipe = tmp_path / "pipe.toml"
    os.mkfifo(pipe)  # before: read_text() waited for a writer for ever
    result = flowsim("run", str(pipe), "--out", str(tmp_path / "x.npz"))
    assert_refused(result.returncode, result.stderr, "pipe.toml: not a scene file")


def test_a_scene_with_too_many_obstacles_is_refused(tmp_path):
    text = Path(__file__).parents[2].joinpath("assets", "scenes", "narrows.toml").read_text()
    scene = tmp_path / "many.toml"
    scene.write_text(text + '\n[[obstacle]]\nmesh = "meshes/cylinder.stl"\nscale = 0.01\n' * 10_000)
    result = flowsim("run", str(scene), "--out", str(tmp_path / "x.npz"))  # before: 10,000 grids built
    assert_refused(result.returncode, result.stderr, "obstacle: 1000", "more than 100")


def test_a_million_eddies_are_refused_before_their_field_fills_memory():
    # before: 1e6 eddies registered in ~1e8 cells (over 20 GB); under the cap, a MemoryError
    result = flowsim("run", "smoke-obstacle", "--steps", "1", "--set", "smoke.eddies.initial=1000000",
                     "--set", "smoke.eddies.max_eddies=1000000", "--out", "x.npz")
    assert_refused(result.returncode, result.stderr, "smoke.eddies.", "out of range")


def test_an_obstacle_grid_too_big_to_count_in_int64_is_refused():
    # 3e10 nodes a side: the int64 product wrapped round and passed the node limit (before: a
    # ValueError traceback from numpy)
    result = flowsim("run", "stream-3d", "--steps", "1", "--set", "obstacle.0.scale=10000", "--set", "water.spacing=1e-6",
                     "--set", "water.radius=2.5e-6", "--set", "water.pressure_radius=2e-6", "--set", "water.block=[]",
                     "--set", "water.emitter=[]", "--set", "water.sink=[]", "--out", "x.npz")
    assert_refused(result.returncode, result.stderr, "rock.obj: a grid of", "exceeds MAX_GRID_NODES")


def test_steps_beyond_the_scene_bound_are_refused():
    result = flowsim("run", "narrows", "--steps", str(10**12), "--out", "x.npz")  # before: ran for ever
    assert_refused(result.returncode, result.stderr, "--steps: must be at most 10000000")


# ------------------------------------------------------------------------------------------------
# the broad matrix, through one child


def test_out_never_writes_through_what_lies_at_its_part_file(tmp_path):
    """flowsim run writes X.part, then renames it to X. Before: a link at X.part (to a file outside
    the output folder) was written through, and a hard link's other file overwritten."""
    outside = tmp_path / "outside"
    outside.mkdir()
    victim = outside / "victim.txt"
    victim.write_text("keep me\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.npz.part").symlink_to(victim)
    os.link(victim, out / "b.npz.part")
    for name, kind in (("a.npz", "is a link"), ("b.npz", "exists")):
        result = flowsim("run", "narrows", "--steps", "1", "--quiet", "--out", str(out / name))
        assert_refused(result.returncode, result.stderr, f"{name}.part {kind}", "remove it first")
    assert victim.read_text() == "keep me\n" and sorted(p.name for p in outside.iterdir()) == ["victim.txt"]
    assert sorted(p.name for p in out.iterdir()) == ["a.npz.part", "b.npz.part"]


def test_a_part_file_made_during_the_run_is_not_written_through(tmp_path):
    """The check before the run cannot see a link made while it runs: the .part is created
    exclusively when it is written (app/runfile.py), and the run refused then, in one line."""
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me\n")
    code = (
        "import os, sys\n"
        "from flowsim_app import cli\n"
        "real = cli.check_out\n"
        "def check_then_plant(flag, out):\n"
        "    path = real(flag, out)\n"
        f"    os.symlink({str(victim)!r}, out + '.part')\n"
        "    return path\n"
        "cli.check_out = check_then_plant\n"
        f"sys.exit(cli.main(['run', 'narrows', '--steps', '1', '--quiet', '--out', {str(tmp_path / 'x.npz')!r}]))\n"
    )
    result = child([sys.executable, "-c", code])
    assert_refused(result.returncode, result.stderr, "--out: cannot write", "x.npz.part")
    assert victim.read_text() == "keep me\n" and not (tmp_path / "x.npz").exists()


def _make_files(tmp: Path) -> None:
    """The hostile files the matrix names."""
    (tmp / "folder.toml").mkdir()
    (tmp / "binary.toml").write_bytes(bytes(range(256)) * 20)
    (tmp / "huge.toml").write_text("# padding\n" * 200_000)  # 2 MB
    (tmp / "deep.toml").write_text("v = " + "[" * 50_000 + "]" * 50_000)
    os.mkfifo(tmp / "pipe.stl")
    os.mkfifo(tmp / "pipe.npz")
    (tmp / "folder.stl").mkdir()
    (tmp / "notes.txt").write_text("not a run's output\n")


def _matrix(tmp: Path) -> list[tuple[list[str], str]]:
    """(argv, a piece of the refusal that names the setting) for each case, files in `tmp`."""
    out = str(tmp / "x.npz")

    def run(*args):
        return ["run", *args, "--out", out, "--quiet"]

    def set_(key_value, scene="narrows"):
        return run(scene, "--set", key_value)

    return [
        # numeric flags
        (run("narrows", "--steps", "0"), "--steps: must be at least 1"),
        (run("narrows", "--steps", "-5"), "--steps: must be at least 1"),
        (run("narrows", "--steps", DIGITS), "--steps: invalid int value"),
        (run("narrows", "--steps", "nan"), "--steps: invalid int value: 'nan'"),
        (run("narrows", "--steps", "1e3"), "--steps: invalid int value"),
        (run("narrows", "--every", "0"), "--every: must be at least 1"),
        (run("narrows", "--every", str(10**12)), "--every: must be at most"),
        (run("narrows", "--steps", "10000000", "--every", "1"), "--every: 10000000 steps saved every 1"),
        (run("narrows", "--seed", "-1"), "--seed: must be in [0, 2**63 - 1]"),
        (run("narrows", "--seed", str(2**64)), "--seed: must be in"),
        (run("narrows", "--seed", DIGITS), "--seed: invalid int value"),
        (run("narrows", "--quality", "x" * 5000), "--quality: invalid choice"),
        (run("narrows", "--steps", str(10**11)), "--steps: must be at most 10000000"),
        (run("narrows", "--steps", "inf"), "--steps: invalid int value: 'inf'"),
        (run("narrows", "--every", "-3"), "--every: must be at least 1"),
        (run("narrows", "--every", "nan"), "--every: invalid int value: 'nan'"),
        (run("narrows", "--every", DIGITS), "--every: invalid int value"),
        # --out
        (["run", "narrows", "--out", ""], "--out: "),
        # a pipe, not /dev/null: a regression must not replace a system file (the old code, as root,
        # renamed its .npz over /dev/null)
        (["run", "narrows", "--out", str(tmp / "pipe.npz")], "pipe.npz exists and is not a regular file"),
        (["run", "narrows", "--out", str(tmp / ("a" * 300))], "--out: "),
        (["run", "narrows", "--out", str(tmp / "binary.toml" / "x.npz")], "--out: the folder"),
        (["run", "narrows", "--out", str(tmp / "bad\x00name.npz")], "holds a NUL byte"),  # before: a traceback
        (["run", "narrows", "--out", str(tmp / "notes.txt")], "notes.txt exists and is not an .npz"),  # before: replaced
        # scene paths
        (run(str(tmp / "folder.toml")), "folder.toml: not a scene file"),
        (run(str(tmp / "binary.toml")), "binary.toml: cannot read the scene"),
        (run(str(tmp / "huge.toml")), "huge.toml: 2000000 bytes is too big"),
        (run(str(tmp / "deep.toml")), "deep.toml: cannot read the scene (arrays or tables nested too deep)"),
        (run("x" * 100_000), "unknown scene 'xxx"),
        (run(""), "unknown scene ''"),
        (run("/etc/passwd"), "unknown scene '/etc/passwd'"),
        (run("../../../../etc/passwd"), "unknown scene '../../../../etc/passwd'"),
        (run("/dev/zero"), "unknown scene '/dev/zero'"),
        (run("/proc/self/environ"), "unknown scene '/proc/self/environ'"),
        (run(str(tmp / "missing.toml")), "unknown scene"),
        # --set values: NaN, inf, huge, negative, wrong types and lengths, long strings
        (set_("water.alpha"), "--set 'water.alpha': expected key=value"),
        (set_("=5"), "the key '' is malformed"),
        (set_("water..alpha=1"), "the key 'water..alpha' is malformed"),
        (set_("nosuch.key=1"), "unknown parameter 'nosuch'"),
        (set_("scene.nosuch=1"), "scene.nosuch: unknown parameter"),
        (set_("water.alpha="), "water.alpha: expected a number"),
        (set_('water.alpha="0.01"'), "water.alpha: expected a number"),
        (set_("water.alpha=1979-05-27"), "water.alpha: expected a number"),  # a TOML date
        (set_("water.budget=1.5"), "water.budget: expected a whole number"),
        (set_("water.budget=true"), "water.budget: expected a number"),
        (set_("scene.steps=0"), "scene.steps: 0 is out of range"),
        (set_("scene.seed=-1"), "scene.seed: -1 is out of range"),
        (set_("quality.draft=5"), "quality.draft: expected a list"),
        (set_("water.block.0=5"), "name a key of one item"),
        (set_("water.alpha=nan"), "water.alpha: must be finite"),
        (set_("water.alpha=1e309"), "water.alpha: must be finite"),
        (set_("water.alpha=-inf"), "water.alpha: must be finite"),
        (set_(f"water.alpha={DIGITS}"), "--set water.alpha: cannot read the value"),
        (set_("water.alpha=" + "1" * 400), "water.alpha: an integer of about 400 digits is out of range"),
        (set_("water.alpha=-1"), "water.alpha: -1.0 is out of range"),
        (set_("water.alpha=" + "x" * 100_000), "water.alpha: expected a number"),
        (set_("water.alpha=[1, 2]"), "water.alpha: expected a number"),
        (set_("water.budget=1e30"), "water.budget: 1000000000000000019884624838656 is out of range"),
        (set_("water.budget=-5"), "water.budget: -5 is out of range"),
        (set_("water.dt=0"), "water.dt: 0.0 is out of range"),
        (set_("water.spacing=1e300"), "water.spacing: 1e+300 is out of range"),
        (set_("water.radius=1e300"), "water.radius: R = 1e+300 m is over 20 spacings"),
        (set_("water.beta=true"), "water.beta: expected a number"),
        (set_("water.method=" + "x" * 100_000), "water.method: 'xxx"),
        (set_("water." + "x" * 100_000 + "=1"), "the key 'water.xxx"),
        (set_("water.gravity=[]"), "water.gravity: expected 2 components"),
        (set_("water.gravity=[1, 2, 3]"), "water.gravity: expected 2 components"),
        (set_("water.gravity=[[1, 2], [3]]"), "water.gravity[0]: expected a number"),
        (set_("water.gravity=" + "[" * 5000 + "]" * 5000), "--set water.gravity: cannot read the value"),
        (set_("water.gravity=[1e300, 1e300]"), "water.gravity: |gravity| = 1.414e+300"),
        (set_("water.gravity={a = 1}"), "water.gravity: expected a list of 2 numbers"),
        (set_("water.settle_time=60", "dam-break-2d") + ["--set", "water.dt=1e-6"], "water.settle_time: 60.0 s is 6e+07"),
        (set_("water.block.99.velocity=[0, 0]"), "water.block.99 has no item 99"),
        (set_("water.block.\u00b2.velocity=[0, 0]"), "has no item \u00b2"),  # isdigit() but not int()
        (set_("water.block.-1.velocity=[0, 0]"), "has no item -1"),
        (set_("water.emitter.0.upper=[1e6, 1e6]"), "water.emitter[0]: one inflow layer holds 1e+08 points"),  # 1e6 m at h = 1 cm
        (set_("domain.upper=[1e300, 1]"), "domain.upper[0]: 1e+300 is out of range"),
        (set_("domain.upper=[1e-300, 1]"), "domain: upper"),
        (set_("domain.open=[\"w+\"]"), "domain.open: 'w+' is not one of"),
        (set_("scene.dimension=4"), "scene.dimension: 4 is out of range"),
        (set_("scene=5"), "scene: expected a table"),
        (set_("obstacle=7"), "obstacle: expected an array of tables"),
        (set_("obstacle.0.scale=nan"), "obstacle[0].scale: must be finite"),
        (set_("obstacle.0.scale=0"), "obstacle[0].scale: 0.0 is out of range"),
        (set_("obstacle.0.translate=[1e300, 0]"), "obstacle[0].translate[0]: 1e+300 is out of range"),
        (set_("obstacle.0.rotate=[0, 0, 1e300]"), "obstacle[0].rotate[2]: 1e+300 is out of range"),
        # meshes outside assets/: devices, pipes, folders, binary and text files
        (set_('obstacle.0.mesh="/dev/zero"'), "/dev/zero: not a regular file"),
        (set_(f'obstacle.0.mesh="{tmp / "pipe.stl"}"'), "pipe.stl: not a regular file"),
        (set_(f'obstacle.0.mesh="{tmp / "folder.stl"}"'), "folder.stl: not a regular file"),
        (set_(f'obstacle.0.mesh="{tmp / "binary.toml"}"'), "binary.toml: not a mesh"),
        (set_('obstacle.0.mesh="../../../../../../etc/hostname"'), "etc/hostname: "),
        # smoke, fire, eddies
        (set_("smoke.eddies.omega_max=1e300", "smoke-obstacle"), "smoke.eddies.omega_max: 1e+300 is out of range"),
        (set_("smoke.eddies.omega_max=1100", "smoke-obstacle"), "smoke.eddies.omega_max: the rim speed"),
        (set_("smoke.eddies.radius_max=1e300", "smoke-obstacle"), "smoke.eddies.radius_max: 1e+300 is out of range"),
        (set_("smoke.eddies.fixed=[{centre = [1, 1], radius = 1e-300, omega = 1}]", "smoke-obstacle"),
         "smoke.eddies.fixed[0].radius: 1e-300 is out of range"),
        (set_("smoke.eddies.spawn_rate=inf", "smoke-obstacle"), "smoke.eddies.spawn_rate: must be finite"),
        (set_("smoke.eddies.reference_dt=1e-300", "smoke-obstacle"), "smoke.eddies.reference_dt: 1e-300 is out of range"),
        (set_("smoke.source.0.amount=1e300", "smoke-obstacle"), "smoke.source[0].amount: 1e+300 is out of range"),
        (set_("smoke.particle_density=1e-300", "smoke-obstacle"), "smoke.particle_density: 1e-300 is out of range"),
        (set_("smoke.repulsion_radius=1e-300", "smoke-obstacle"), "smoke.repulsion_radius: 1e-300 is out of range"),
        (set_("smoke.max_particles=1e12", "smoke-obstacle"), "smoke.max_particles: 1000000000000 is out of range"),
        (set_("image.resolution=100000", "smoke-obstacle"), "image.resolution: 100000 is out of range"),
        (set_("scene.dt=1e-300", "smoke-obstacle"), "scene.dt: 1e-300 is out of range"),
        (set_("fire.rate=1e300", "flame"), "fire.rate: 1e+300 is out of range"),
        (set_("fire.emit_velocity=[0, 1e300]", "flame"), "fire.emit_velocity: |emit_velocity| = 1e+300"),
        (set_("fire.pressure_coefficient=1e300", "flame"), "fire.pressure_coefficient: 1e+300 is out of range"),
        (set_("fire.fuel_upper=[1e300, 1]", "flame"), "fire.fuel_upper[0]: 1e+300 is out of range"),
        # other subcommands and their flags
        (["frobnicate"], "invalid choice: 'frobnicate'"),
        (["x" * 100_000], "invalid choice"),
        ([], "the following arguments are required: command"),
        (["run"], "the following arguments are required"),
        (["bench", "water", "--sizes", "abc"], "--sizes: expected up to 32 particle counts"),
        (["bench", "water", "--sizes", DIGITS], "--sizes: expected up to 32 particle counts"),
        (["bench", "water", "--sizes", "0,-1"], "--sizes: expected up to 32 particle counts"),
        (["bench", "water", "--repeats", "0"], "--repeats: must be in [1, 1000]"),
        (["bench", "water", "--steps", str(10**12)], "--steps: must be in [1, 100000]"),
        (["bench", "water", "--dimension", "4"], "--dimension: invalid choice"),
        (["bench", "scenes", "--sim-seconds", "nan"], "--sim-seconds: must be finite"),
        (["bench", "scenes", "--sim-seconds", "1e300"], "--sim-seconds: must be in (0, 600]"),
        (["stability", "--out", str(tmp / "st"), "--workers", "-1"], "--workers: must be in [0, "),
        (["stability", "--out", str(tmp / "st"), "--workers", str(10**6)], "--workers: must be in [0, "),
        (["stability", "--out", "/dev/null/x"], "--out: /dev/null is not a folder"),
        (["chart", "--out", str(tmp / "ch"), "--workers", DIGITS], "--workers: invalid int value"),
    ]


MATRIX_SIZE = len(_matrix(Path("/nonexistent")))


@pytest.fixture(scope="module")
def matrix(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hostile")
    _make_files(tmp)
    cases = _matrix(tmp)
    result = child([sys.executable, str(DRIVER)], timeout=600, stdin=json.dumps([argv for argv, _ in cases]))
    # a child killed part way (its timeout, the memory cap) leaves the later cases without a line
    return cases, [json.loads(line) for line in result.stdout.splitlines()], result.stderr


def test_the_matrix_ran_every_case(matrix):
    cases, results, stderr = matrix
    assert len(results) == len(cases), stderr[-3000:]
    assert max(r["maxrss_mb"] for r in results) < 1500  # nothing was built to be refused


@pytest.mark.parametrize("k", range(MATRIX_SIZE), ids=[needle[:40] for _, needle in _matrix(Path("/nonexistent"))])
def test_each_hostile_input_is_refused_in_one_line(matrix, k):
    cases, results, _ = matrix
    assert k < len(results), "the child did not get this far"
    assert_refused(results[k]["code"], results[k]["stderr"], cases[k][1])
