"""A stand-in for viser's GUI and scene API, for tests that build the control panel
(app/viewer/controls.py) without a browser: each `add_*` makes a Handle that records what it was
made with and runs its callbacks when a test `fire`s it, as a browser's message would."""

from __future__ import annotations

from types import SimpleNamespace


class Handle:
    """A GUI element as Controls makes it: its kind, label, arguments, value, options (a
    dropdown's) and callbacks; `fire(value)` is a browser moving it (the handle is its client)."""

    def __init__(self, kind, label, args, kw):
        self.kind, self.label, self.args, self.kw = kind, label, args, kw
        self.value = kw.get("initial_value", args[-1] if args else None)
        self.options = args[0] if kind == "dropdown" else None
        self.disabled = kw.get("disabled", False)
        self.callbacks = []

    def on_update(self, fn):
        self.callbacks.append(fn)
        return fn

    on_click = on_upload = on_update

    def fire(self, value=None):
        if value is not None:
            self.value = value
        for fn in self.callbacks:
            fn(SimpleNamespace(client=self, target=self))

    def remove(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass


class Gui:
    """Every `add_*` makes a Handle; `find(label)` is the first with that label, `latest(label)`
    the one the last build made (the handles of earlier builds stay, as a browser may still send
    from them)."""

    def __init__(self):
        self.handles: list[Handle] = []

    def __getattr__(self, name):
        if not name.startswith("add_"):
            raise AttributeError(name)

        def add(label="", *args, **kw):
            handle = Handle(name[4:], label, args, kw)
            self.handles.append(handle)
            return handle

        return add

    def find(self, label) -> Handle:
        return next(h for h in self.handles if h.label == label)

    def latest(self, label) -> Handle:
        return [h for h in self.handles if h.label == label][-1]
