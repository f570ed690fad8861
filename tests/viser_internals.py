"""What the tests read of viser's internals, in one place, each with its reason.

flowsim's own viser layer (app/viewer/browser_gate.py and its rooms) guards holes in viser itself
(docs/viser-notes.md). A test of such a guard has to look where viser keeps the state the hole is
in: its websocket server's buffers, connections and thread, a handle's state behind its public
properties, its upload book. viser has no public API for any of these; the tests read them here
only, read against the viser the viewer's layer was (browser_gate.VISER_CHECKED).
"""

from __future__ import annotations

import importlib

import numpy as np
import viser
from viser import GaussianSplatHandle


def websocket_server(server: viser.ViserServer):
    """The server's websocket server (infra.WebsockServer): the buffers, connections and thread
    every guard of the viser layer stands in front of."""
    return server._websock_server


def broadcast_buffer(server: viser.ViserServer):
    """The shared message buffer every new browser is replayed: where an upload's acknowledgements
    pile up (viser-notes §4)."""
    return websocket_server(server)._broadcast_buffer


def live_connections(server: viser.ViserServer) -> dict:
    """client id -> the websocket connection, with its remote address: how a test finds its own
    browser's id."""
    return dict(websocket_server(server)._live_connections)


def client_states(server: viser.ViserServer) -> dict:
    """client id -> viser's per-browser state: what a departed browser must leave behind (§5)."""
    return dict(websocket_server(server)._client_state_from_id)


def buffer_events(server: viser.ViserServer) -> list:
    """The asyncio.Events of every message buffer (the shared one and each browser's): the ones
    viser sets from any thread (§9)."""
    ws = websocket_server(server)
    return [ws._broadcast_buffer.message_event] + [s.message_buffer.message_event for s in client_states(server).values()]


def loop_thread_id(server: viser.ViserServer) -> int:
    """The id of the thread running viser's event loop (§9)."""
    return websocket_server(server)._server_thread.ident


def held_uploads(api) -> int:
    """The uploads a GuiApi holds parts of: what an upload guard must free (§4)."""
    return len(api._current_file_upload_states)


def state_of(handle):
    """A GUI or gizmo handle's state behind its properties: what viser echoes to the other
    browsers before any callback runs (§3b)."""
    return handle._impl


def gui_handle(server: viser.ViserServer, uuid: str):
    """The shared panel's handle of a control, by the uuid a browser sends."""
    return server.gui._gui_input_handle_from_uuid[uuid]


def gizmo(server: viser.ViserServer, name: str):
    """The handle of the gizmo (transform controls) named `name`, and its state behind the pose."""
    handle = server.scene._handle_from_transform_controls_name[name]
    return handle, handle._impl_aux


def tunnel_module():
    """The module whose ViserTunnel a share-URL request would open (stubbed by the test that
    holds no tunnel opens, §1)."""
    return importlib.import_module("viser._viser")


def packed_splats(centres, covariances, rgbs, opacities) -> np.ndarray:
    """(K, 8) uint32: K splats as viser's own handle packs them, to compare a packing with."""
    out = np.zeros((len(centres), 8), np.uint32)
    GaussianSplatHandle._pack_centers(out, centres)
    GaussianSplatHandle._pack_covariances(out, covariances)
    GaussianSplatHandle._pack_rgba(out, rgbs=rgbs, opacities=opacities)
    return out
