"""The browser viewer (viser): one simulation, streamed live to any number of browsers.

One module per concern, each importing only those above it in this list (and none of them viser's
private API but browser_gate.py and its two rooms):
  data.py          plain data passed between the threads (SceneInfo, Frame, ObstacleView, ...);
  drawing.py       what is drawn, as plain numpy: colours, trails, eddy circles, cameras;
  splats.py        3D smoke and fire as Gaussian splats within a budget, 3D eddies (rings) as loops;
  sliders.py       which parameters get a slider (each model's, from flowsim_core.models), values <-> parameters;
  bounds.py        the margin to the stability bounds, the warnings, auto dt, the real-time factor;
  auto_quality.py  the `auto` quality level's controller on the chart's ladder (app/chart/ladder.py);
  commands.py      `Commands`, the protocol a panel sends by (the Viewer implements it);
  control_checks.py  each control's check of what a browser sends, the refusals (a panel's base);
  panels.py        the set of panels on show (Panels), kept in sync, asked for a control's check;
  controls.py      a control panel (Controls): its folders and widgets, its obstacle gizmos;
  obstacle_map.py  the viewer's uids and labels for the core's obstacles; placing a new mesh;
  frame.py         a frame copied out of the simulation, its statistics and measures; the stream thread;
  surface.py       3D water's surface: a mesh of the particles, built in a child process at a governed rate;
  live_panel.py    the live panel and the charts;
  nodes.py         the scene nodes, updated each frame;
  message_checks.py  what a browser may send, as plain checks: an Origin, a PNG's header, a value's kind;
  refusal_notes.py telling a browser of its refusals, a few at once, the rest told later;
  viser_events.py  viser's internals: its message buffers' events set on the server's event loop only;
  viser_uploads.py viser's internals: the uploads in flight, capped and counted as they stream in;
  browser_gate.py  viser's internals: the checks on what browsers send, the few reads viser has no API for;
  classroom.py     who gets the controls (the presenter's link and token, its tries limited);
  capture.py       recording and snapshots;
  request_handlers.py  `Running`: the running session and what a request does to it;
  request_queue.py     `Requests`, the thread-safe inbox: each value checked, then posted;
  loop.py          the simulation thread: it runs the queue, steps, and publishes frames;
  server.py        the Viewer: the server's life cycle and threads, what the panels read and call;
  cli.py           `flowsim-viewer` (also `python -m flowsim_app.viewer`).
"""

import os as _os

# The viewer's simulation shares the machine's cores with the stream, the surface worker and often
# the browser itself. OpenMP's threads (numba's parallel kernels) that spin while they wait for
# work then hold a core the others need, and a kernel waits on a thread that is not running: with
# one Chromium drawing the default scene on two cores, stream-3d's draft read 0.07-0.11x real
# time with OpenMP's default wait policy and 0.34x with PASSIVE (with a websocket client alone,
# 0.69x and 0.68x; `python -m tools.browser_rtf`, `python -m flowsim_app.bench.viewer`). Set before
# the first kernel loads OpenMP; a value the user set wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .browser_gate import VISER_CHECKED as VISER_CHECKED
from .capture import on_white as on_white
from .capture import recording_html as recording_html
from .classroom import PRESENTER_PATH as PRESENTER_PATH
from .commands import Commands as Commands
from .controls import Controls as Controls
from .data import DisplaySettings as DisplaySettings
from .data import Frame as Frame
from .data import ObstacleView as ObstacleView
from .data import SceneInfo as SceneInfo
from .data import View as View
from .server import FPS as FPS
from .server import Viewer as Viewer
from .server import default_scene as default_scene
