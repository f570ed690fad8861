"""What a browser may send, as plain checks on values (no viser here; browser_gate.py applies them to
viser's messages): the websocket's Origin, a PNG's header, and whether a value is of a control's kind
and survives viser's cast and its echo to every browser; `Refused`, how a check says no.
"""

from __future__ import annotations

import ipaddress
import math
import socket
from collections.abc import Iterable

MAX_TEXT = 4096  # characters in a text or dropdown value
SAFE_INT = 2**53  # integers beyond this cannot reach a browser exactly (JavaScript's doubles)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class Refused(Exception):
    """A browser's request refused: `title` and `body` are what its user is told."""

    def __init__(self, title: str, body: str):
        super().__init__(f"{title}: {body}")
        self.title, self.body = title, body


def shown(value) -> str:
    """A value a browser sent, as a refusal quotes it: its repr, cut to 40 characters."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def allowed_origins(host: str, port: int, extra: Iterable[str] = ()) -> frozenset[str]:
    """The Origin headers accepted on the websocket: this server's own pages (loopback names, the
    host it was bound to and, bound to every interface, this machine's names and addresses), and
    `extra` (flowsim-viewer --allow-origin). Besides these, a page served at any of this machine's
    addresses is let in (same_address_origin)."""
    hosts = {"127.0.0.1", "localhost", "[::1]"}
    if host in ("0.0.0.0", "::", ""):
        try:
            name = socket.gethostname()
            hosts |= {name, socket.getfqdn()}
            hosts |= set(socket.gethostbyname_ex(name)[2])
        except OSError:
            pass
    else:
        hosts.add(f"[{host}]" if ":" in host and not host.startswith("[") else host)
    own = {f"http://{h.lower()}:{port}" for h in hosts if h}
    return frozenset(own | {normal_origin(o) for o in extra})


def normal_origin(origin: str) -> str:
    return origin.strip().rstrip("/").lower()


def same_address_origin(origin: str, host: str | None, port: int) -> bool:
    """A page this server served at an IP address (a browser on the network opening
    http://192.168.1.20:PORT/ of a server bound to every interface): the Origin is the Host the
    browser asked for, and that is an address, not a name (a name could be another site's,
    re-pointed at this machine: DNS rebinding)."""
    if not host or normal_origin(origin) != f"http://{host.strip().lower()}":
        return False
    name, _, given_port = host.strip().rpartition(":")
    try:
        ipaddress.ip_address(name.strip("[]"))
    except ValueError:
        return False
    return given_port == str(port)


def png_size(payload: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG's header, or None when `payload` is not a still PNG (no
    signature, no header first, or an animation: viser's decoder reads every frame of an APNG)."""
    if len(payload) < 33 or payload[:8] != PNG_SIGNATURE or payload[12:16] != b"IHDR":
        return None
    width, height = int.from_bytes(payload[16:20], "big"), int.from_bytes(payload[20:24], "big")
    at = 8
    while at + 8 <= len(payload):  # the chunks before the image data: an acTL there makes an APNG
        length, kind = int.from_bytes(payload[at:at + 4], "big"), payload[at + 4:at + 8]
        if kind == b"acTL":
            return None
        if kind == b"IDAT":
            break
        at += 12 + length
    return width, height


def value_fits(current, value) -> bool:
    """Whether `value`, from a browser, is of the kind of a control whose value is `current`, and
    survives viser's cast and its echo to every browser (a 1e30 seed would be a Python int that
    viser cannot encode). Ranges are the controls' business (controls.py)."""
    if isinstance(current, tuple):
        return (isinstance(value, (list, tuple)) and len(value) == len(current) and len(current) > 0
                and all(_scalar_fits(current[0], v) for v in value))
    return _scalar_fits(current, value)


def viser_cast(current, value):
    """`value` as viser casts it for a control whose value is `current` (GuiApi._handle_gui_updates):
    to the type of the value, or of a tuple's first item. Only for a value that `value_fits`."""
    if isinstance(current, tuple):
        return tuple(type(current[0])(v) for v in value)
    return type(current)(value)


def plain_numbers(value, most: int = 8) -> bool:
    """A list of at most `most` plain numbers (what viser reads a pose from)."""
    return (isinstance(value, (list, tuple)) and len(value) <= most
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value))


def _scalar_fits(current, value) -> bool:
    if isinstance(current, bool):
        return isinstance(value, bool)
    if isinstance(current, int):
        return (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                and abs(value) <= SAFE_INT)
    if isinstance(current, float):
        return isinstance(value, (int, float)) and not isinstance(value, bool) and (
            isinstance(value, float) or abs(value) <= SAFE_INT)
    if isinstance(current, str):
        return isinstance(value, str) and len(value) <= MAX_TEXT
    return False  # an upload's value, or None: never from a GUI update
