"""flowsim's layer around viser's internals: what the viewer needs that viser has no public handle
for, and the checks that stand between a browser and viser's handlers.

It and its two rooms, viser_uploads.py (the uploads in flight) and viser_events.py (the buffers'
events set on the event loop), are the only modules of the viewer that touch viser's private API
(tests/test_viewer_package.py checks that). Everything here was read against viser VISER_CHECKED; each use fails soft should viser
change (a helper returns None, `BrowserGate.install` returns a note of what it could not install), so
that the viewer keeps working with less. docs/viser-notes.md has each hole, why, and a minimal
reproduction, for reporting upstream.

The guard (`BrowserGate(server, ...).install()`), a firewall for every message a browser sends:

  * one decision per message, before any of viser's handlers sees it: viser hands each incoming
    message to two dispatchers (the server's and the connection's), both wrapped here, and the
    first to run decides for both;
  * a share-URL request is refused (viser would open a public tunnel for any browser);
  * a GUI update may carry a value only, of the control's own kind, for a control of the shared
    panel or of that browser's own panel (viser would set any field of the handle: its callbacks,
    `removed`, its props), and a value that control's own check refuses (`value_check`, the
    panel's ranges and options) never reaches viser: viser echoes a value to every other browser
    before any callback of the server's runs, so a refusal there would come after the others saw it;
  * a gizmo's pose is checked the same way (`value_check` of the gizmo), before viser echoes it
    to the others;
  * a message viser cannot decode (a pose of "abc", an unknown type) reaches the guard as an
    `Undecodable`, refused or dropped, instead of closing the sender's connection (1011);
  * an upload is capped in size and checked as it streams in, at most one in flight per browser
    (viser believes the declared size and holds every part until the last);
  * a render (Snapshot) must be a PNG whose header asks for at most `render_pixels` pixels, and
    no animation (viser decodes whatever comes back);
  * message types viser's client never sends to flowsim's controls are dropped;
  * a websocket from a web page of another origin is closed (viser checks no Origin);
  * what a departed browser held is freed whether or not it ever sent a camera message (viser frees
    uploads and drags only of browsers it counted as clients);
  * the message buffers' events are set on the server's event loop only (viser sets an
    asyncio.Event from whichever thread queues a message).
"""

from __future__ import annotations

import asyncio
import base64
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import msgspec
import viser

from .message_checks import (
    Refused,
    normal_origin,
    plain_numbers,
    png_size,
    same_address_origin,
    shown,
    value_fits,
    viser_cast,
)
from .refusal_notes import RefusalNotes
from .viser_events import set_on_its_loop
from .viser_uploads import Uploads

VISER_CHECKED = "1.1.1"  # the viser version these functions were read against

MAX_UNDECODABLE = 64 * 1024  # bytes: a message viser cannot decode is read again for the guard up to this size
GATE_S = 10.0  # a websocket accepted before the guard is installed waits this long for it at most
_SERVE_LOCK = threading.Lock()  # one guarded ViserServer constructed at a time (serve() patches a class)

# The message types viser's client sends (viser/client/src), by what the guard does with them.
CHECKED = ("GuiUpdateMessage", "FileTransferStartUpload", "FileTransferPart", "GetRenderResponseMessage")
REFUSED = ("ShareUrlRequest", "ShareUrlDisconnect")
PASSED = ("ViewerCameraMessage", "GuiButtonHoldMessage", "ScenePointerMessage", "TransformControlsUpdateMessage",
          "TransformControlsDragStartMessage", "TransformControlsDragEndMessage", "SceneNodeDragMessage",
          "SceneNodeClickMessage", "LocalStorageGetItemResponseMessage", "CommandTriggerMessage",
          "GuiFormSubmitMessage")
# everything else is dropped, e.g. GuiFormDirtyMessage (viser rebroadcasts it as sent; flowsim has no forms)
SENT = ("SetPositionMessage", "SetOrientationMessage")  # what the guard sends back: a gizmo put back


def viser_unchecked() -> str | None:
    """A note when the installed viser is not the one this layer was checked against."""
    if viser.__version__ == VISER_CHECKED:
        return None
    return (f"viser {viser.__version__} is installed, flowsim's use of its internals was checked against "
            f"{VISER_CHECKED}: the presenter's link, recordings' pages and the guard may not work")


# ------------------------------------------------------------------------------------------------
# small reads of viser's internals


def websocket_path(server, client) -> str | None:
    """The path the client's websocket asked for (None if unknown). viser has no public handle on
    a connection's request, so this reads its server's live connections; should that change, the
    token field still unlocks the controls (and the tests of the link fail)."""
    try:
        return str(server._websock_server._live_connections[client.client_id].request.path)
    except (AttributeError, KeyError, TypeError):
        return None


def embed_recording(data: bytes) -> str | None:
    """viser's client page with a .viser recording embedded (None if its page is not found), as
    viser's own `StateSerializer.as_html` builds it, which cannot follow a `serialize()`: the
    client's built index.html in viser's package, and the recording in window.__VISER_EMBED_DATA__."""
    client = Path(viser.__file__).parent / "client" / "build" / "index.html"
    try:
        html = client.read_text()
        head = html.index("</head>")
    except (OSError, ValueError):
        return None
    inject = (f'<script>window.__VISER_EMBED_DATA__="{base64.b64encode(data).decode("ascii")}";'
              "window.__VISER_EMBED_CONFIG__={darkMode:false};</script>")
    return html[:head] + inject + html[head:]


class RecordingMeter:
    """The bytes a recording (viser's StateSerializer) holds so far: its binary buffers and the
    bytes inside its messages (images travel as bytes). viser keeps both in lists it only
    appends to; `update()` reads what was added since the last call. None when viser changed."""

    def __init__(self, serializer):
        self._serializer = serializer
        self._messages = 0
        self._buffers = 0
        self.bytes = 0

    def update(self) -> int | None:
        try:
            messages, buffers = self._serializer._messages, self._serializer._binary_buffers
            new_messages, new_buffers = messages[self._messages:], buffers[self._buffers:]
            self.bytes += sum(_inline_bytes(m) + 64 for _, m in new_messages)
            self.bytes += sum(memoryview(b).nbytes for b in new_buffers)
        except (AttributeError, TypeError, ValueError):
            return None
        self._messages += len(new_messages)
        self._buffers += len(new_buffers)
        return self.bytes


def _inline_bytes(obj, depth: int = 0) -> int:
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return len(obj)
    if depth > 4:
        return 0
    if isinstance(obj, dict):
        return sum(_inline_bytes(v, depth + 1) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(_inline_bytes(v, depth + 1) for v in obj[:64])
    return 0


# ------------------------------------------------------------------------------------------------
# the guard


@dataclass
class Undecodable:
    """A browser's message that viser's decoder refused (a field of the wrong type, an unknown
    type): viser would raise in that browser's reading loop and close its connection (1011). The
    guard sees it instead (its `type` and, for a small message, its fields), and viser ignores it
    (it has no handler for this class)."""

    kind: str
    fields: dict
    error: str


class _Decoder:
    """viser's message class as the websocket server's reading loop uses it (`deserialize` only),
    turning a message it cannot decode into an Undecodable instead of an exception."""

    def __init__(self, message_class):
        self._message_class = message_class

    def deserialize(self, raw: bytes):
        try:
            return self._message_class.deserialize(raw)
        except Exception as exc:
            fields = {}
            if len(raw) <= MAX_UNDECODABLE:
                try:
                    decoded = msgspec.msgpack.decode(raw)
                    fields = decoded if isinstance(decoded, dict) else {}
                except Exception:
                    pass
            kind = fields.get("type") if isinstance(fields.get("type"), str) else "?"
            return Undecodable(kind[:100], fields, f"{type(exc).__name__} decoding a {kind[:100]}")

    def __getattr__(self, name):  # anything else viser asks of its message class
        return getattr(self._message_class, name)


class BrowserGate:
    """Checks every message browsers send to `server` (see the module's docstring). `origins`: the
    Origin headers accepted (None: any); `upload_bytes`: the largest upload, and `upload_total`
    the most held at once by all browsers; `render_pixels`: the largest render accepted;
    `notify(client, title, body, color)` tells a browser; `log(text)` the server's log;
    `value_check(handle)`: the check the viewer applies to a control's (or a gizmo's) values, a
    function that raises ValueError or TypeError with the reason, or None for none."""

    def __init__(self, server, *, origins: frozenset[str] | None, upload_bytes: int, render_pixels: int,
                 notify: Callable, log: Callable[[str], None], upload_total: int | None = None,
                 value_check: Callable[[object], Callable | None] | None = None):
        self.server = server
        self.origins = origins
        self.uploads = Uploads(upload_bytes, upload_total if upload_total is not None else 2 * upload_bytes)
        self.render_pixels = int(render_pixels)
        self._notify = notify
        self._log = log
        self._value_check = value_check
        self.notes = RefusalNotes(self._tell, log)
        self._note = self.notes.note
        self._loop = None
        self._ws = None  # viser's websocket server, once installed
        self._early = None  # the websocket server whose connect hook serve() set before its start
        self._installed = threading.Event()

    # -- installing ------------------------------------------------------------------------------

    def serve(self, **kwargs):
        """`viser.ViserServer(**kwargs)`, with this guard's hook on new websockets in place before
        the server accepts its first one (viser starts serving inside its constructor, and a browser
        tab of another origin that keeps retrying, as viser's own client does, could otherwise get
        in before `install`): a websocket accepted before `install` has finished waits for it (up
        to GATE_S), and is then checked like any other. Sets and returns `self.server`."""
        try:
            from viser import infra
            original = infra.WebsockServer.start
        except (ImportError, AttributeError):  # viser changed: install() hooks in after the start
            self.server = viser.ViserServer(**kwargs)
            return self.server
        me, guard = threading.get_ident(), self

        def start(ws):
            if threading.get_ident() == me and guard._early is None:  # this constructor's server only
                guard._early = ws
                ws.on_client_connect(guard._gate)
                if hasattr(ws, "_message_class"):  # read once, as the server's thread starts
                    ws._message_class = _Decoder(ws._message_class)
            original(ws)

        with _SERVE_LOCK:
            infra.WebsockServer.start = start
            try:
                self.server = viser.ViserServer(**kwargs)
            finally:
                infra.WebsockServer.start = original
        return self.server

    async def _gate(self, conn) -> None:
        """A new websocket: once the guard is installed, its checks (`_on_connect`)."""
        deadline = time.monotonic() + GATE_S
        while not self._installed.is_set() and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        if self._ws is not None:
            await self._on_connect(conn)

    def install(self) -> list[str]:
        """Wrap viser's dispatch and hooks; returns notes of what could not be installed."""
        try:
            return self._install()
        finally:
            self._installed.set()  # websockets waiting at the gate go on (checked, if installed)

    def _install(self) -> list[str]:
        notes = []
        try:
            ws = self.server._websock_server
            self._loop = ws._broadcast_buffer.event_loop
            self.notes.loop = self._loop
            self._messages = _message_classes()
            self._ws = ws
        except AttributeError as exc:
            return [f"the viser guard is not installed ({exc}): browsers are not checked"]
        set_on_its_loop(ws._broadcast_buffer.message_event, self._loop)
        ws._handle_incoming_message = self._wrap(ws._handle_incoming_message)
        for name in REFUSED:  # the handlers that open or close a public tunnel: gone as well
            cls = self._messages.get(name)
            if cls is not None and cls in getattr(ws, "_incoming_handlers", {}):
                ws.unregister_handler(cls)
        if self._early is not ws:  # not started by serve(): from now on (a websocket before is not checked)
            ws.on_client_connect(self._on_connect)
            notes.append("the viser guard was installed after the server started: a browser that connected "
                         "before it is not checked")
        ws.on_client_disconnect(self._on_disconnect)
        if "GuiUpdateMessage" not in self._messages:
            notes.append("viser's GUI messages were not found: GUI updates are not checked")
        return notes

    async def _on_connect(self, conn) -> None:
        """A new websocket (before any of its messages is read): its origin, its buffer's event, and
        its own dispatcher."""
        conn._handle_incoming_message = self._wrap(conn._handle_incoming_message)
        try:
            set_on_its_loop(conn._state.message_buffer.message_event, self._loop)
        except AttributeError:
            pass
        connection = self._ws._live_connections.get(conn.client_id)
        headers = None if connection is None else connection.request.headers
        origin = None if headers is None else headers.get("Origin")
        if (origin is not None and self.origins is not None and normal_origin(origin) not in self.origins
                and not same_address_origin(origin, headers.get("Host"), self.server.get_port())):
            self._note(conn.client_id, f"websocket from origin {origin!r} closed (not this server's page; "
                                       "flowsim-viewer --allow-origin adds one)", tell=False)
            await connection.close(1008, "origin not allowed")

    def streams(self) -> int | None:
        """The websockets the server streams to, camera message or not (viser counts a browser only
        from its first one, but sends the scene to every websocket); None before `install`."""
        try:
            return len(self._ws._live_connections)
        except (AttributeError, TypeError):
            return None

    async def _on_disconnect(self, conn) -> None:
        """Free what a departed websocket held, camera message or not."""
        client_id = conn.client_id
        self.uploads.drop_client(client_id)
        try:
            self.server.gui._drop_uploads_from_client(client_id)
            await self.server.scene._drop_active_drags_for_client(client_id)
        except Exception:  # viser changed: its own disconnect still frees counted clients
            pass
        self.notes.forget(client_id)

    # -- the firewall ----------------------------------------------------------------------------

    def _wrap(self, dispatch):
        async def guarded(client_id, message):
            if self.admit(client_id, message):
                await dispatch(client_id, message)
                if type(message).__name__ == "FileTransferPart":
                    self.uploads.sweep()  # the last part: viser took the file, its acks can go

        return guarded

    def admit(self, client_id: int, message) -> bool:
        """The one decision on a message (cached on it: both dispatchers ask)."""
        verdict = getattr(message, "_flowsim_admitted", None)
        if verdict is None:
            try:
                verdict = self._decide(client_id, message)
            except Refused as exc:
                self._note(client_id, str(exc), title=exc.title, body=exc.body)
                verdict = False
            except Exception as exc:  # a malformed message: fields of the wrong type
                self._note(client_id, f"malformed {type(message).__name__} dropped ({type(exc).__name__})", tell=False)
                verdict = False
            try:
                message._flowsim_admitted = verdict
            except AttributeError:
                pass
        return verdict

    def _decide(self, client_id: int, message) -> bool:
        kind = type(message).__name__
        if kind in REFUSED:
            raise Refused("Refused", "sharing this viewer by a public link is off on this server")
        if kind == "GuiUpdateMessage":
            return self._gui_update(client_id, message)
        if kind == "FileTransferStartUpload":
            return self._upload_start(client_id, message)
        if kind == "FileTransferPart":
            return self.uploads.part(client_id, message)
        if kind == "GetRenderResponseMessage":
            return self._render(client_id, message)
        if kind == "TransformControlsUpdateMessage":
            return self._pose(client_id, message)
        if isinstance(message, Undecodable):
            return self._undecodable(client_id, message)
        return kind in PASSED

    def _gui_update(self, client_id: int, message) -> bool:
        if not isinstance(message.uuid, str) or not isinstance(message.updates, dict):
            raise TypeError("uuid or updates")
        handle = self._input_handle(client_id, message.uuid)
        if handle is None:
            return False  # not a control of this browser's (or one just removed): nothing to tell
        label = getattr(handle, "label", None) or "a control"
        if set(message.updates) != {"value"}:
            fields = ", ".join(sorted(map(str, message.updates)))[:80]
            self._revert(client_id, message.uuid, handle)
            raise Refused("Refused", f"{label}: only a control's value can be changed (not {fields})")
        value, current = message.updates["value"], handle._impl.value
        if type(handle).__name__ == "GuiUploadButtonHandle" or not value_fits(current, value):
            self._revert(client_id, message.uuid, handle)
            raise Refused("Refused", f"{label}: {shown(value)} is not a value for this control")
        why = self._checked(handle, viser_cast(current, value))
        if why is not None:
            self._revert(client_id, message.uuid, handle)
            raise Refused("Refused", f"{label}: {why}")
        return True

    def _checked(self, handle, value) -> str | None:
        """Why the viewer's own check of `handle` refuses `value` (None: it takes it, or has none)."""
        check = self._value_check(handle) if self._value_check is not None else None
        if check is None:
            return None
        try:
            check(value)
        except (ValueError, TypeError) as exc:
            return str(exc) or type(exc).__name__
        return None

    def _pose(self, client_id: int, message) -> bool:
        """A gizmo dragged: its pose checked before viser reads it or echoes it to the others."""
        return self._check_pose(client_id, message.name, message.position, message.wxyz)

    def _undecodable(self, client_id: int, message: Undecodable) -> bool:
        """A message viser's decoder refused: a pose that is not numbers is refused as a pose (the
        sender told, its gizmo put back); any other is dropped as malformed."""
        fields = message.fields
        if message.kind == "TransformControlsUpdateMessage" and isinstance(fields.get("name"), str):
            if not self._check_pose(client_id, fields["name"], fields.get("position"), fields.get("wxyz")):
                return False
        raise TypeError(message.error)

    def _check_pose(self, client_id: int, name, position, wxyz) -> bool:
        if not isinstance(name, str):
            raise TypeError("name")
        handle = self._gizmo(client_id, name)
        if handle is None:
            return True  # not a gizmo of this browser's: viser ignores it
        check = self._value_check(handle) if self._value_check is not None else None
        if check is None:
            if not (plain_numbers(position, 3) and len(position) == 3 and plain_numbers(wxyz, 4) and len(wxyz) == 4):
                raise TypeError("position or wxyz")
            return True
        why = self._checked(handle, (position, wxyz))
        if why is not None:
            self._put_back(client_id, name, handle)
            raise Refused("Refused", why)
        return True

    def _gizmo(self, client_id: int, name: str):
        """The transform gizmo `name` of the shared scene or of this browser's own, None if neither."""
        apis = [self.server.scene]
        client = self.server.get_clients().get(client_id)
        if client is not None:
            apis.append(client.scene)
        for api in apis:
            handle = getattr(api, "_handle_from_transform_controls_name", {}).get(name)
            if handle is not None and not handle._impl.removed:
                return handle
        return None

    def _put_back(self, client_id: int, name: str, handle) -> None:
        """Show the refused browser the gizmo where the server has it."""
        client = self.server.get_clients().get(client_id)
        if client is None:
            return
        try:
            wxyz, position = tuple(map(float, handle._impl.wxyz)), tuple(map(float, handle._impl.position))
            connection = client._websock_connection
            connection.queue_message(self._messages["SetOrientationMessage"](name=name, wxyz=wxyz))
            connection.queue_message(self._messages["SetPositionMessage"](name=name, position=position))
        except Exception:
            pass

    def _input_handle(self, client_id: int, uuid: str):
        """The control `uuid` of the shared panel or of this browser's own, None if neither."""
        handle = self.server.gui._gui_input_handle_from_uuid.get(uuid)
        if handle is None:
            client = self.server.get_clients().get(client_id)
            if client is not None:
                handle = client.gui._gui_input_handle_from_uuid.get(uuid)
        if handle is None or handle._impl.removed:
            return None
        return handle

    def _revert(self, client_id: int, uuid: str, handle) -> None:
        """Show the refused browser the control's value again (the server kept it)."""
        client = self.server.get_clients().get(client_id)
        if client is None or isinstance(handle._impl.value, bool):
            return
        try:
            cls = self._messages["GuiUpdateMessage"]
            client._websock_connection.queue_message(cls(uuid, {"value": handle._impl.value}))
        except Exception:
            pass

    def _upload_start(self, client_id: int, message) -> bool:
        source = message.source_component_uuid
        handle = self._input_handle(client_id, source) if isinstance(source, str) else None
        if handle is None or type(handle).__name__ != "GuiUploadButtonHandle":
            return False  # no upload button of this browser's
        return self.uploads.start(client_id, message, handle._impl.gui_api)

    def _render(self, client_id: int, message) -> bool:
        """A render must be a still PNG of at most render_pixels: anything else becomes viser's
        'could not capture' (an empty payload), so the Snapshot fails at once, undecoded."""
        payload = message.payload
        size = png_size(payload) if isinstance(payload, (bytes, bytearray)) else None
        if size is None or not 0 < size[0] * size[1] <= self.render_pixels:
            message.payload = b""  # admitted, empty: the waiting Snapshot fails now, not at its timeout
            what = "not a still PNG" if size is None else f"{size[0]} × {size[1]} pixels"
            self._note(client_id, f"render refused: {what}", title="Snapshot refused",
                       body=f"the browser sent {what}; at most {self.render_pixels:,} pixels are taken")
        return True

    def _tell(self, client_id: int, title: str, body: str) -> None:
        client = self.server.get_clients().get(client_id)
        if client is not None:
            self._notify(client, title, body, "red")

    @property
    def refused(self) -> list[tuple[int, str]]:
        """(client id, what) of the latest refusals, for tests and logs."""
        return self.notes.refused

    @property
    def refusal_count(self) -> int:
        """Refusals since the start (`refused` keeps the latest hundred)."""
        return self.notes.count


def _message_classes() -> dict[str, type]:
    from viser import _messages

    return {name: getattr(_messages, name) for name in (*CHECKED, *REFUSED, *PASSED, *SENT) if hasattr(_messages, name)}
