"""The live panel and the charts (stream thread only): what every browser sees of the numbers,
watchers included.

The live panel is one HTML element: state; speed (step time, steps/s, the real-time factor,
frames/s); the margin to the stability bound at the fastest particle's speed and the dt in use, in
the margin's colour (bounds.py); a warning while the settings are outside the safe region; counts;
while a new session is built, what the build is doing (BuildNote: "settling the water: 40 %").

The charts are uPlot plots of the measures the frames carry (frame.py's `measures`), HISTORY
samples each; which charts a scene gets depends on its models.
"""

from __future__ import annotations

import html
import math
import threading
import weakref

import numpy as np

from .bounds import LEVEL_COLOURS, level, margin_text, ms, rtf_text
from .data import SceneInfo
from .frame import LEDGER

HISTORY = 600  # chart samples kept (5 minutes at frame.MEASURE_EVERY)
LEDGER_COLOURS = ("#333333", "#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd")  # one per frame.LEDGER entry
PANEL_STYLE = "font-size: 0.875rem; line-height: 1.5; padding: 0 0.5rem"  # as viser's markdown text


def chart_specs(info: SceneInfo) -> list[tuple[str, list[tuple[str, str, str]]]]:
    """(title, [(measure key, label, colour), ...]) of each chart the scene gets."""
    specs = []
    if "water" in info.models:
        specs.append(("Kinetic energy (J/kg)", [("ke", "½|v|² mean", "#1f77b4")]))
        specs.append(("Deepest penetration (mm)", [("penetration_mm", "depth", "#d62728")]))
    if "smoke" in info.models:
        specs.append(("Smoke ledger (smoke)", [(f"ledger_{n}", n, c) for n, c in zip(LEDGER, LEDGER_COLOURS)]))
        specs.append(("Density spread (m)", [("spread", "RMS radius", "#8c564b")]))
    if info.has_eddies:
        specs.append(("Eddies", [("eddies", "eddies", "#17becf")]))
    if "fire" in info.models:
        specs.append(("Fire particles", [("fire", "particles", "#ff7f0e")]))
    return specs


class BuildNote:
    """One line for the live panel while a session is built ("settling the water: 40 %"): `set` by
    the thread that builds it (loop.py's make_session), read by the stream thread at each refresh
    of a panel. A panel the stream thread does not refresh yet (no frame shown: the first scene is
    still being built) is written by `set` itself. One per viewer (server.py hands it to both)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._text: str | None = None
        self._unshown: weakref.WeakSet = weakref.WeakSet()  # panels that have shown no frame yet

    @property
    def text(self) -> str | None:
        return self._text

    def set(self, text: str) -> None:
        with self._lock:
            self._text = text
            unshown = list(self._unshown)
        for panel in unshown:
            panel.stats.content = _panel_html([html.escape(text)])

    def clear(self) -> None:
        with self._lock:
            self._text = None

    def waiting(self, panel: LivePanel) -> None:
        with self._lock:
            self._unshown.add(panel)

    def shown(self, panel: LivePanel) -> None:
        with self._lock:
            self._unshown.discard(panel)


class LivePanel:
    """The "Live" folder (state, rates, counts, browsers) and the "Charts" folder."""

    def __init__(self, server, note: BuildNote):
        self.server = server
        self.note = note
        self.history: dict[str, list[float]] = {}
        self.charts: list[tuple] = []
        gui = server.gui
        self.live = gui.add_folder("Live", order=10)
        with self.live:
            self.stats = gui.add_html("starting...")
        self.chart_folder = None
        note.waiting(self)

    def build_charts(self, info: SceneInfo) -> None:
        gui = self.server.gui
        if self.chart_folder is not None:
            self.chart_folder.remove()
        self.history = {}
        self.charts = []
        self.chart_folder = gui.add_folder("Charts", order=11, expand_by_default=True)
        with self.chart_folder:
            for title, series in chart_specs(info):
                data = tuple(np.zeros(1) for _ in range(len(series) + 1))
                handle = gui.add_uplot(
                    data=data,
                    series=({"label": "t (s)"},) + tuple({"label": lab, "stroke": col, "width": 2} for _, lab, col in series),
                    title=title, scales={"x": {"time": False, "auto": True}, "y": {"auto": True}},
                    legend={"show": len(series) > 1}, aspect=2.0,
                )
                self.charts.append((handle, [k for k, _, _ in series]))

    def record(self, m: dict) -> None:
        """Append a frame's measures and redraw the charts."""
        for key, value in m.items():
            series = self.history.setdefault(key, [])
            series.append(float(value))
            if len(series) > HISTORY:
                del series[: len(series) - HISTORY]
        t = self.history.get("t", [])
        if len(t) < 2:
            return
        for handle, keys in self.charts:
            cols = [np.asarray(t, np.float64)]
            for k in keys:
                v = self.history.get(k, [])
                cols.append(np.asarray(([math.nan] * (len(t) - len(v)) + v)[-len(t):], np.float64))
            handle.data = tuple(cols)

    def show(self, info: SceneInfo, playing: bool, stats: dict, stream_rate: float) -> None:
        self.note.shown(self)
        lines = [
            f"<b>{html.escape(info.name)}</b> · {'running' if playing else 'paused'} · step {stats.get('step', 0)} · "
            f"t = {stats.get('time', 0.0):.3f} s",
            f"step {stats.get('step_ms', 0.0):.1f} ms · {stats.get('steps_per_s', 0.0):.1f} steps/s · "
            f"<b>{rtf_text(stats.get('rtf', 0.0))}</b> · stream {stream_rate:.0f} frames/s",
        ]
        bounds = stats.get("bounds")
        if bounds is not None:
            dt = f"dt {ms(stats.get('dt', bounds.dt))}" + (" (auto)" if stats.get("auto_dt") else "")
            lines.append(_coloured(level(bounds), f"● {dt} · {margin_text(bounds)}"))
        for warning in (stats.get("warning"), *stats.get("ring_notes", ())):
            if warning:
                lines.append(_coloured("outside", f"⚠ {html.escape(warning, quote=False)}"))
        if stats.get("auto_quality"):
            lines.append(html.escape(stats["auto_quality"], quote=False))
        counts = []
        if "water" in info.models:
            counts.append(f"water {stats.get('water', 0):,} particles")
        if "eddies" in stats:
            counts.append(f"{stats['eddies']} eddies ({stats.get('fixed', 0)} fixed)")
        if "smoke" in stats:
            counts.append(f"smoke {stats['smoke']:,}")
        if "fire" in stats:
            counts.append(f"fire {stats['fire']:,}")
        lines.append(" · ".join(counts))
        lines.append(f"{len(self.server.get_clients())} browsers")
        building = self.note.text
        if building is not None:
            lines.append(f"<b>{html.escape(building)}</b>")
        self.stats.content = _panel_html(lines)


def _panel_html(lines: list[str]) -> str:
    return f'<div style="{PANEL_STYLE}">' + "<br>".join(lines) + "</div>"


def _coloured(name: str, text: str) -> str:
    return f'<span style="color: {LEVEL_COLOURS[name]}">{text}</span>'
