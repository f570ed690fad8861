"""`flowsim-viewer` (app/viewer/cli.py): bad arguments are one line and exit code 2. (Ctrl-C and a
served scene: tests/test_viewer_bench.py runs it in its own process.)"""

import pytest

from flowsim_app.viewer.cli import main as viewer_main


def test_unknown_scene_is_one_line_and_exit_2(capsys):
    assert viewer_main(["--scene", "no-such-scene"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown scene 'no-such-scene'" in err[0]
    with pytest.raises(SystemExit) as exc:
        viewer_main(["--port", "70000"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        viewer_main(["--quality", "best"])
    assert exc.value.code == 2
