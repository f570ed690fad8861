"""The uploads browsers stream in: one room of flowsim's layer around viser's internals (with
viser_events.py and browser_gate.py, which hands it the upload messages).

viser believes an upload's declared size and holds every part until the last, for any browser that
names a transfer. Here each upload is capped in size as it is announced and counted as it streams
in, at most one in flight per browser and `total` bytes for all; a part of a transfer another
browser started is dropped; a stalled upload (no part for UPLOAD_STALL_S) and a departed browser's
are forgotten, with the parts and acknowledgements viser keeps of them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from .message_checks import Refused, shown

MIN_PART = 64 * 1024  # bytes: an upload in smaller parts is refused (viser's client sends 512 KiB)
UPLOAD_STALL_S = 60.0  # an upload with no part for this long is dropped


@dataclass
class _Upload:
    client_id: int
    api: object  # the GuiApi whose upload button it goes to
    declared: int
    parts: int
    received: int = 0
    last: float = 0.0


class Uploads:
    """The uploads in flight (transfer id -> what was announced and received so far); `largest`
    bytes for one upload, `total` for all at once."""

    def __init__(self, largest: int, total: int):
        self.largest = int(largest)
        self.total = int(total)
        self._uploads: dict[str, _Upload] = {}

    def start(self, client_id: int, message, api) -> bool:
        """A FileTransferStartUpload for an upload button of the browser's (`api`, its GuiApi):
        admitted, dropped (False) or refused (Refused, what its user is told)."""
        self.sweep()
        transfer = message.transfer_uuid
        if not isinstance(transfer, str) or len(transfer) > 100 or transfer in self._uploads:
            return False
        size, parts, name = message.size_bytes, message.part_count, message.filename
        if not (isinstance(size, int) and isinstance(parts, int) and isinstance(name, str)):
            raise TypeError("size, parts or name")
        if not 0 <= size <= self.largest:
            raise Refused("Upload refused", f"{shown(name)}: {size / 2**20:.1f} MiB, more than the "
                                            f"{self.largest / 2**20:.0f} MiB this server takes")
        if not (size > 0) <= parts <= max(1, -(-size // MIN_PART)) or len(name) > 255:
            raise Refused("Upload refused", f"{shown(name)}: {parts} parts for {size} bytes")
        if any(u.client_id == client_id for u in self._uploads.values()):
            raise Refused("Upload refused", "another upload from this browser is still in progress")
        if sum(u.declared for u in self._uploads.values()) + size > self.total:
            raise Refused("Upload refused", "the server is receiving other uploads: try again in a moment")
        self._uploads[transfer] = _Upload(client_id, api, size, parts, last=time.monotonic())
        return True

    def part(self, client_id: int, message) -> bool:
        """A FileTransferPart: admitted only for an upload this browser started, within its size."""
        upload = self._uploads.get(message.transfer_uuid) if isinstance(message.transfer_uuid, str) else None
        if upload is None or upload.client_id != client_id:
            return False  # not an upload this browser started (viser would take another's parts)
        content = message.content
        if not isinstance(content, (bytes, bytearray)) or not isinstance(message.part_index, int):
            self.drop(message.transfer_uuid)
            raise TypeError("content or part index")
        upload.received += len(content)
        upload.last = time.monotonic()
        if upload.received > upload.declared:
            self.drop(message.transfer_uuid)
            raise Refused("Upload refused", f"the file is bigger than the {upload.declared} bytes it was "
                                            "announced with")
        return True

    def drop(self, transfer: str) -> None:
        """Forget an upload: viser's parts of it, and the acknowledgements viser keeps for ever
        in the shared buffer (one a part, replayed to every new browser)."""
        upload = self._uploads.pop(transfer, None)
        if upload is None:
            return
        try:
            upload.api._current_file_upload_states.pop(transfer, None)
            buffer = upload.api._websock_interface.get_message_buffer()
            if buffer.persistent_messages:
                buffer.remove_from_buffer(lambda m: type(m).__name__ == "FileTransferPartAck"
                                          and getattr(m, "transfer_uuid", None) == transfer)
        except Exception:
            pass

    def drop_client(self, client_id: int) -> None:
        """Forget what a departed browser was uploading."""
        for transfer, upload in list(self._uploads.items()):
            if upload.client_id == client_id:
                self.drop(transfer)

    def sweep(self) -> None:
        """Forget finished uploads (viser took them), drop stalled ones."""
        now = time.monotonic()
        for transfer, upload in list(self._uploads.items()):
            try:
                finished = transfer not in upload.api._current_file_upload_states
            except AttributeError:
                finished = True
            if finished or now - upload.last > UPLOAD_STALL_S:
                self.drop(transfer)
