"""The viewer package's own rules (app/viewer/__init__.py): each module imports only those above it
in the package's list (no cycle), and only the viser layer (browser_gate.py and its rooms
viser_uploads.py and viser_events.py) touches private names: viser's, or the core's."""

import ast
from pathlib import Path

import flowsim_app.viewer as package
from flowsim_app.viewer import Commands, Viewer

FOLDER = Path(package.__file__).parent
ORDER = ("data", "drawing", "splats", "sliders", "bounds", "auto_quality", "commands", "control_checks", "panels", "controls",
         "obstacle_map", "frame", "surface", "live_panel", "nodes", "message_checks", "refusal_notes", "viser_events",
         "viser_uploads", "browser_gate",
         "classroom", "capture", "request_handlers", "request_queue", "loop", "server", "cli", "__main__", "__init__")
PRIVATE_API = ("viser_events", "viser_uploads", "browser_gate")  # flowsim's layer around viser's internals


def modules():
    for path in sorted(FOLDER.glob("*.py")):
        yield path.stem, ast.parse(path.read_text())


def test_the_list_names_every_module():
    assert {name for name, _ in modules()} == set(ORDER)


def test_each_module_imports_only_those_above_it():
    for name, tree in modules():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                imported = [node.module] if node.module else [a.name for a in node.names]
                for other in imported:
                    assert ORDER.index(other) < ORDER.index(name), f"{name}.py imports {other}.py"


def _private(attr: str) -> bool:
    return attr.startswith("_") and not attr.startswith("__")


def test_only_the_viser_layer_touches_private_names():
    for name, tree in modules():
        if name in PRIVATE_API:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and _private(node.attr):
                assert isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"), \
                    f"{name}.py line {node.lineno}: .{node.attr} of another object"
            if isinstance(node, ast.ImportFrom) and node.level == 0:
                assert not any(_private(part) for part in node.module.split(".")), f"{name}.py imports {node.module}"
                assert not any(_private(a.name) for a in node.names), f"{name}.py imports a private name"


def test_the_viewer_is_the_commands_its_panels_send():
    members = set(Commands.__annotations__) | {k for k in vars(Commands) if not k.startswith("_")}
    viewer = Viewer("channel-circle", port=0)  # not started: a Viewer has every member from the start
    assert members and all(hasattr(viewer, m) for m in members if m not in ("scene",))
    assert hasattr(Viewer, "scene")  # a property of the running session


def test_the_viewer_makes_openmp_threads_wait_asleep_unless_told_otherwise():
    # OpenMP reads OMP_WAIT_POLICY once, when numba's first parallel kernel loads it: importing the
    # viewer must set it first (PASSIVE), and leave a value the user chose alone
    import os
    import subprocess
    import sys

    code = "import os, flowsim_app.viewer, numba; numba.get_num_threads(); print(os.environ['OMP_WAIT_POLICY'])"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    for given, expected in ((None, "PASSIVE"), ("ACTIVE", "ACTIVE")):
        run_env = env if given is None else {**env, "OMP_WAIT_POLICY": given}
        out = subprocess.run([sys.executable, "-c", code], env=run_env, capture_output=True, text=True, timeout=120)
        assert out.returncode == 0 and out.stdout.strip() == expected, out.stderr[-500:]
