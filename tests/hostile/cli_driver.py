"""Runs `flowsim` argv lists through the command line's `main`, in this one process, one after
another, and prints one JSON line per run: {"code", "stderr", "maxrss_mb"}. The hostile tests start
it in a child with a wall-clock timeout and an address-space cap, so that many refusals cost one
start-up (the imports take seconds) while a hang or a runaway allocation still cannot escape.

Reads a JSON list of argv lists on stdin. A run that raises is reported with its traceback and
code 1, as Python would exit.
"""

import contextlib
import io
import json
import resource
import sys
import traceback

from flowsim_app.cli import main

for argv in json.loads(sys.stdin.read()):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:  # noqa: BLE001 - what a user would see, for the test to judge
            traceback.print_exc()
            code = 1
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"code": code, "stderr": err.getvalue(), "maxrss_mb": rss}), flush=True)
