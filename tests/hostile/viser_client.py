"""A small client for viser's websocket protocol, to play a hostile browser against a real viewer.

It speaks what viser's own client speaks (viser/client/src, viser/_messages.py): each message to the
server is one msgpack map, the message's fields and its "type"; each websocket message from the
server is a window of messages (decoded by app/bench/viewer.py's `decode_window`). Unlike a
browser it sends whatever it is told to: fields a browser never sets, sizes it does not mean,
requests whose button is hidden.

`HostileClient(port)` connects to 127.0.0.1 only, reads every window on its own thread (so that it
never slows the server unless told not to read), and keeps what it saw: the GUI elements by uuid
(`uuid_of(label)`), the notifications, the frames (windows updating a node under /flow/) and the
close code. Every wait has a timeout.
"""

from __future__ import annotations

import struct
import threading
import time
import uuid as uuidlib
import zlib
from collections import deque
from collections.abc import Callable

import msgspec
import viser
import zstandard
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from flowsim_app.bench.viewer import decode_window, is_frame

HISTORY = 256  # values kept per element (seen, poses)
PART_BYTES = 512 * 1024  # viser's client sends uploads in parts of this size (UploadButton.tsx)

CAMERA = {
    "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 1.0], "fov": 1.0, "near": 0.01, "far": 100.0,
    "image_height": 480, "image_width": 640, "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 1.0, 0.0],
}


def encode(type_: str, **fields) -> bytes:
    """One message to the server, as viser's client encodes it."""
    return msgspec.msgpack.encode({"type": type_, **fields})


def png_header(width: int, height: int) -> bytes:
    """A PNG whose header says width x height RGBA pixels, all transparent: a few bytes per
    million pixels on the wire, width * height * 4 bytes once decoded."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    row = b"\x00" + bytes(4 * width)
    compressor = zlib.compressobj(9)
    idat = b"".join(compressor.compress(row) for _ in range(height)) + compressor.flush()
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def _is_uuid(text: str) -> bool:
    try:
        uuidlib.UUID(text)
    except ValueError:
        return False
    return True


class HostileClient:
    """One websocket to the viser server on 127.0.0.1:`port`, at `path`. `origin`: the Origin header
    a browser would send (None: none, as non-browser clients send). `camera`: send a camera
    message at once (viser counts a websocket as a client from its first). `read`: read windows
    (False: never read, as a stalled browser); `decode`: decode them (False: only count them, for
    many clients at once). `render`: what to answer a render request with
    (bytes, or a function of the request; None: never answer)."""

    def __init__(self, port: int, path: str = "/", *, origin: str | None = None, camera: bool = True,
                 read: bool = True, decode: bool = True, render: bytes | Callable[[dict], bytes] | None = None,
                 open_timeout: float = 10.0):
        self.url = f"ws://127.0.0.1:{port}{path}"
        self.render = render
        self.lock = threading.Lock()
        self.decode = decode
        self.elements: dict[str, dict] = {}  # uuid -> {"type", "label", "value", "props"}
        self.nodes: dict[str, dict] = {}  # scene node name -> the message that made it
        self.removed: set[str] = set()
        # the values updates brought, per uuid, and the positions and wxyz per scene node: the latest
        # HISTORY of each (the live panel's text changes every frame: a soak must not grow with it)
        self.seen: dict[str, deque] = {}
        self.poses: dict[str, deque] = {}
        self.notifications: list[dict] = []  # props of each NotificationShowMessage: title, body, color
        self.frames = 0
        self.windows = 0
        self.types: set[str] = set()
        self.render_requests: list[dict] = []
        self.close_code: int | None = None
        self.error: str | None = None
        self.ws = connect(self.url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                          origin=origin, open_timeout=open_timeout, close_timeout=2)
        self._dctx = zstandard.ZstdDecompressor()
        self._reader = None
        if read:
            self._reader = threading.Thread(target=self._read, name="hostile-reader", daemon=True)
            self._reader.start()
        if camera:
            try:
                self.camera()
            except ConnectionClosed:  # refused at once: `close_code` says why
                pass

    # -- reading --------------------------------------------------------------------------------

    def _read(self) -> None:
        try:
            while True:
                payload = self.ws.recv()
                if self.decode:
                    self._take(decode_window(payload, self._dctx))
                else:
                    self.windows += 1
        except ConnectionClosed as exc:
            self.close_code = exc.rcvd.code if exc.rcvd is not None else 1006
        except Exception as exc:  # a broken window is a finding, not a crash of the test
            self.error = f"{type(exc).__name__}: {exc}"

    def _take(self, messages: list[dict]) -> None:
        answers = []
        with self.lock:
            self.windows += 1
            if is_frame(messages):
                self.frames += 1
            for m in messages:
                kind = m.get("type", "")
                self.types.add(kind)
                if kind.startswith("Gui") and kind.endswith("Message") and "container_uuid" in m:
                    props = m.get("props") or {}
                    self.elements[m["uuid"]] = {"type": kind, "label": props.get("label"),
                                                "value": m.get("value"), "props": props}
                elif "name" in m and "props" in m:
                    self.nodes[m["name"]] = m
                elif kind == "GuiUpdateMessage" and m.get("uuid") in self.elements:
                    element = self.elements[m["uuid"]]
                    for key, value in (m.get("updates") or {}).items():
                        if key == "value":
                            element["value"] = value
                            self.seen.setdefault(m["uuid"], deque(maxlen=HISTORY)).append(value)
                        else:
                            element["props"][key] = value
                            if key == "label":
                                element["label"] = value
                elif kind in ("SetPositionMessage", "SetOrientationMessage") and "name" in m:
                    self.poses.setdefault(m["name"], deque(maxlen=HISTORY)).append(m.get("position", m.get("wxyz")))
                elif kind == "GuiRemoveMessage":
                    self.elements.pop(m.get("uuid"), None)
                    self.removed.add(m.get("uuid"))
                elif kind == "NotificationShowMessage":
                    self.notifications.append(m.get("props") or {})
                elif kind == "GetRenderRequestMessage":
                    self.render_requests.append(m)
                    if self.render is not None:
                        answers.append(m)
        for m in answers:
            payload = self.render(m) if callable(self.render) else self.render
            self.send("GetRenderResponseMessage", payload=payload, render_uuid=m["render_uuid"])

    def wait_for(self, predicate: Callable[[], bool], timeout: float = 20.0, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                state = f"; the connection: closed {self.close_code}" if self.closed else ""
                state += f"; reading failed: {self.error}" if self.error else ""
                raise AssertionError(f"timed out after {timeout} s waiting for {what}{state}")
            time.sleep(0.02)

    def uuid_of(self, label: str, kind: str | None = None) -> str | None:
        """The uuid of the (latest) element labelled `label`, or None."""
        with self.lock:
            found = [u for u, e in self.elements.items() if e["label"] == label and (kind is None or e["type"] == kind)]
        return found[-1] if found else None

    def uuid_starting(self, prefix: str, kind: str | None = None) -> str | None:
        """The uuid of the (latest) element whose label starts with `prefix`, or None."""
        with self.lock:
            found = [u for u, e in self.elements.items() if str(e["label"] or "").startswith(prefix)
                     and (kind is None or e["type"] == kind)]
        return found[-1] if found else None

    def value_of(self, uuid: str):
        with self.lock:
            return self.elements[uuid]["value"]

    def wait_uuid(self, label: str, kind: str | None = None, timeout: float = 30.0) -> str:
        self.wait_for(lambda: self.uuid_of(label, kind) is not None, timeout, f"the element {label!r}")
        return self.uuid_of(label, kind)

    def titles(self) -> list[str]:
        with self.lock:
            return [str(n.get("title", "")) for n in self.notifications]

    def told(self, text: str) -> bool:
        """Whether a notification's title or body contains `text` (case-insensitive)."""
        text = text.lower()
        with self.lock:
            return any(text in f"{n.get('title', '')} {n.get('body', '')}".lower() for n in self.notifications)

    def wait_told(self, text: str, timeout: float = 20.0) -> None:
        self.wait_for(lambda: self.told(text), timeout, f"a notification saying {text!r} (got {self.titles()})")

    def wait_frames(self, n: int, timeout: float = 30.0) -> None:
        start = self.frames
        self.wait_for(lambda: self.frames >= start + n, timeout, f"{n} frames")

    @property
    def closed(self) -> bool:
        return self.close_code is not None

    # -- sending --------------------------------------------------------------------------------

    def send(self, type_: str, **fields) -> None:
        self.ws.send(encode(type_, **fields))

    def send_raw(self, data: bytes) -> None:
        self.ws.send(data)

    def camera(self, **overrides) -> None:
        self.send("ViewerCameraMessage", **{**CAMERA, **overrides})

    def update(self, uuid: str, **updates) -> None:
        """A GUI update with any fields, as viser's client sends {value: ...}."""
        self.send("GuiUpdateMessage", uuid=uuid, updates=updates)

    def set_value(self, label: str, value) -> None:
        self.update(self.wait_uuid(label), value=value)

    def click(self, label: str) -> None:
        self.update(self.wait_uuid(label, "GuiButtonMessage"), value=True)

    def share_url_request(self) -> None:
        self.send("ShareUrlRequest")

    def start_upload(self, button: str, name: str, size: int, parts: int | None = None,
                     transfer: str | None = None) -> str:
        """Announce an upload of `size` bytes in `parts` parts to the upload button `button` (a
        uuid, or a label); returns the transfer's uuid."""
        source = button if _is_uuid(button) else self.wait_uuid(button)
        transfer = transfer or str(uuidlib.uuid4())
        parts = max(1, -(-size // PART_BYTES)) if parts is None else parts
        self.send("FileTransferStartUpload", source_component_uuid=source, transfer_uuid=transfer, filename=name,
                  mime_type="application/octet-stream", part_count=parts, size_bytes=size)
        self._upload_source = source
        return transfer

    def send_part(self, transfer: str, index: int, content: bytes, source: str | None = None) -> None:
        self.send("FileTransferPart", source_component_uuid=source or self._upload_source, transfer_uuid=transfer,
                  part_index=index, content=content)

    def upload(self, button: str, name: str, data: bytes) -> str:
        """An honest upload, as viser's client sends one."""
        transfer = self.start_upload(button, name, len(data))
        for i in range(max(1, -(-len(data) // PART_BYTES))):
            self.send_part(transfer, i, data[i * PART_BYTES:(i + 1) * PART_BYTES])
        return transfer

    def close(self) -> None:
        try:
            self.ws.close()
        except Exception:
            pass
        if self._reader is not None:
            self._reader.join(timeout=5)

    def __enter__(self) -> HostileClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
