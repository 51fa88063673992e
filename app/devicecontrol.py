"""Devices under the operator's control (issue 14): per-panel Connect / Disconnect /
Restart, the driver's declared parameters as a form, and the faults the status bar and
the Events tab show.

* :class:`DeviceControl` — the buttons and the parameter form of one device panel.  The
  commands go to the acquisition (``acq.control(name, action)``, ``acq.configure(name,
  changes)``: in the worker process through its pipe, else in this process) and from
  there to the engine and the driver; what the panel shows as the device's state comes
  back from the engine's reports (the counters' ``link``: connected / connecting /
  reconnecting / faulted / disconnected), never from what was asked for.
* The form is generated from the parameters the driver declares
  (:class:`devices.params.Param`: name, unit, range or choices, doc); values are
  validated where the device lives (the driver's :class:`devices.params.Params`) and a
  refused value is shown with the driver's reason, in red, beside the form.
* :class:`FaultMonitor` (no Qt) — turns the counters into the faults the operator must
  act on, each with what to do ("Line board 2L: port socket://… gone — check the
  board's cable and power, then Restart"), and the alarm / recovery lines for Events.
"""

from __future__ import annotations

import math
from typing import Any

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QPushButton,
    QScrollArea,
    QVBoxLayout,
    QWidget,
)

#: how the rig's device types are named to the operator, and what to check
LABELS = {"linecam": "Line board", "tilt": "Tilt sensor", "areacam": "Area camera",
          "wallcam": "Wall camera", "turntable": "Turntable", "replay": "Replay camera"}
CHECK = {"linecam": "check the board's cable and power", "tilt": "check the sensor's cable",
         "areacam": "check the camera's cable", "wallcam": "check the camera's cable",
         "turntable": "check the controller's cable", "replay": "check the file"}
#: parameters a driver reads only when it connects: say so (Restart applies them)
AT_CONNECT = {"url", "baudrate", "camera_id", "protocol", "address", "source", "backend",
              "width", "height", "bcd_bytes", "path", "dataset", "bank", "slots", "buffers",
              "seed"}
#: not shown: the simulated rig's internal endpoints
HIDDEN_SIM = {"url", "source"}
LINK_COLORS = {"connected": "#1a7f37", "connecting": "#b35900", "reconnecting": "#c62828",
               "faulted": "#c62828", "disconnected": "#777777"}


def device_label(kind: str, name: str) -> str:
    return f"{LABELS.get(kind, 'Device')} {name}"


def _short(err: str) -> str:
    """The OS's words of an error ("connection refused", "no such file or directory")."""
    if "[Errno" in err:
        err = err.rsplit("]", 1)[1].strip()
        err = err.split(": '", 1)[0].split(': "', 1)[0]
    return err[:1].lower() + err[1:]


def _reason(c: dict) -> str:
    """The device's last error as a short phrase naming its port."""
    err = str(c.get("last_error") or "")
    port = c.get("port")
    for head in ("connection lost: ", "cannot connect: "):
        if err.startswith(head):
            err = err[len(head):]
    if port:
        return f"port {port} gone ({_short(err) or 'no connection'})"
    return _short(err) or "no connection"


def fault_message(kind: str, name: str, c: dict, running: bool) -> str | None:
    """What the operator must know and do about device ``name`` (counters ``c``), or
    None when there is nothing to do."""
    label = device_label(kind, name)
    if not c.get("enabled", True):
        return None                                      # disconnected on purpose
    if c.get("twin_fault"):
        return (f"{label}: {c['twin_fault']} — press Restart on its panel (starts the "
                "simulator again), or Stop then Start")
    if not running:
        return None
    link = c.get("link")
    if link == "reconnecting":
        return f"{label}: {_reason(c)} — {CHECK.get(kind, 'check it')}, then Restart"
    if link == "faulted":
        why = "connected but sends nothing"
        return f"{label}: {why} — {CHECK.get(kind, 'check it')}, then Restart"
    return None


class FaultMonitor:
    """Faults from the counters (no Qt).  ``update(stats, running)`` returns the Events
    lines of this poll: ``(device, "ALARM", text)`` when a fault appears or changes,
    ``(device, "info", "recovered: …")`` when it clears.  ``faults`` holds the current
    ones (device → text), in rig order."""

    def __init__(self, kinds: dict[str, str]):
        self.kinds = dict(kinds)
        self.faults: dict[str, str] = {}
        #: device → the twin process fault behind its fault (one cause, many devices)
        self.causes: dict[str, str] = {}
        #: retry events not listed while the device's fault is shown (per device)
        self.retries: dict[str, int] = {}

    def quiet(self, ev) -> bool:
        """True for an engine retry event of a device whose fault is already shown
        (``cannot connect … retry in``, ``connecting`` churn): Events lists the alarm and
        the recovery, not every attempt in between (counted in ``retries``)."""
        if ev.device not in self.faults:
            return False
        m = ev.message
        churn = (ev.kind == "error" and m.startswith("cannot connect")) or (
            ev.kind == "state" and (m.startswith("disconnected -> connecting")
                                    or m.startswith("connecting -> disconnected")))
        if churn and ev.kind == "error":
            self.retries[ev.device] = self.retries.get(ev.device, 0) + 1
        return churn

    def update(self, stats: dict, running: bool) -> list[tuple[str, str, str]]:
        now: dict[str, str] = {}
        causes: dict[str, str] = {}
        for name, kind in self.kinds.items():
            c = stats.get(name)
            if isinstance(c, dict):
                m = fault_message(kind, name, c, running)
                if m:
                    now[name] = m
                    if c.get("enabled", True) and c.get("twin_fault"):
                        causes[name] = str(c["twin_fault"])
        out = []
        for name, m in now.items():               # an alarm when a fault appears
            if name not in self.faults:
                out.append((name, "ALARM", m))
        for name in self.faults:
            if name not in now:
                c = stats.get(name) or {}
                how = c.get("link", "stopped") if running else "acquisition stopped"
                n = self.retries.pop(name, 0)
                tries = f"; {n} reconnect attempt(s) before, not listed" if n else ""
                out.append((name, "info", f"{device_label(self.kinds[name], name)}: "
                                          f"recovered ({how}){tries}"))
        self.faults, self.causes = now, causes
        return out

    def status_text(self) -> str | None:
        if not self.faults:
            return None
        if self.causes:                 # one process took several devices: say it once
            cause = next(iter(self.causes.values()))
            names = [n for n, c in self.causes.items() if c == cause]
            rest = [n for n in self.faults if n not in names]
            return (f"FAULT — {cause}: {', '.join(names)} gone — press Restart on a device "
                    "panel (starts the simulator again), or Stop then Start"
                    + (f"   (+{len(rest)} more: {', '.join(rest)})" if rest else ""))
        first = next(iter(self.faults.values()))
        more = len(self.faults) - 1
        return "FAULT — " + first + (f"   (+{more} more: "
                                     f"{', '.join(list(self.faults)[1:])})" if more else "")


def _declared(device) -> tuple:
    """The parameters the driver declares (a real driver or the worker's DeviceInfo)."""
    spec = getattr(device, "PARAMS", ())
    return tuple(spec)


def _values(device) -> dict:
    p = getattr(device, "params", {})
    return p.as_dict() if hasattr(p, "as_dict") else dict(p)


def _text(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


class DeviceControl(QWidget):
    """Connect / Disconnect / Restart and the parameter form of one device.

    ``acq``: the acquisition (``control``, ``configure``); ``kind``: the rig's device
    type; ``sim``: a simulated device (its internal endpoint is not shown).
    ``buttons`` is a row meant for the panel's header; the widget itself is the form."""

    def __init__(self, name: str, kind: str, device, acq, sim: bool = False,
                 parent: QWidget | None = None):
        super().__init__(parent)
        self.name, self.kind, self.device, self.acq = name, kind, device, acq
        self.buttons = QWidget()
        row = QHBoxLayout(self.buttons)
        row.setContentsMargins(0, 0, 0, 0)
        self.connect_button = QPushButton("Connect")
        self.disconnect_button = QPushButton("Disconnect")
        self.restart_button = QPushButton("Restart")
        tips = {"connect": "open the device and stream (it stays connected across Stop/Start)",
                "disconnect": "close this device only; the others keep acquiring",
                "restart": "close and open the device now (a simulated device whose process "
                           "ended is started again)"}
        for b, act in ((self.connect_button, "connect"), (self.disconnect_button, "disconnect"),
                       (self.restart_button, "restart")):
            b.setToolTip(tips[act])
            b.clicked.connect(lambda _=False, a=act: self.command(a))
            row.addWidget(b)
        self.enabled = name not in getattr(acq, "disabled", ())
        self._buttons_for(self.enabled)
        self.last_reply: str = ""
        # ---------------------------------------------------------------- the form
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        form_box = QWidget()
        self.form = QFormLayout(form_box)
        self.form.setLabelAlignment(Qt.AlignRight)
        self.editors: dict[str, tuple[Any, QWidget]] = {}
        vals = _values(device)
        for p in _declared(device):
            if sim and p.name in HIDDEN_SIM:
                continue
            ed = self._editor(p, vals.get(p.name, p.default))
            unit = f" ({p.unit})" if p.unit else ""
            lab = QLabel(f"{p.name}{unit}")
            tip = (p.doc + "; " if p.doc else "") + p._allowed()
            if p.name in AT_CONNECT:
                tip += "; applied at the next connection (Restart)"
            lab.setToolTip(tip)
            ed.setToolTip(tip)
            self.form.addRow(lab, ed)
            self.editors[p.name] = (p, ed)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setWidget(form_box)
        lay.addWidget(scroll, 1)
        self.apply_button = QPushButton("Apply")
        self.apply_button.setToolTip("send the changed values to the device; a value the "
                                     "driver refuses is named with the reason")
        self.apply_button.clicked.connect(self.apply)
        self.apply_button.setEnabled(bool(self.editors))
        lay.addWidget(self.apply_button)
        self.result = QLabel("" if self.editors else "this driver declares no parameters")
        self.result.setWordWrap(True)
        lay.addWidget(self.result)
        self.refresh_values()

    def refresh_values(self) -> None:
        """Show the values the device has where it lives (the rig adds some of its own,
        e.g. a simulated board's ``clock_sync``): an empty change returns them all."""
        try:
            vals = self.acq.configure(self.name, {})
        except Exception:            # no acquisition (yet): the rig file's values stay
            return
        if isinstance(vals, dict):
            p = self.device.params
            if isinstance(p, dict):
                p.update(vals)
            self.set_values(vals)

    # ---------------------------------------------------------------- editors
    def _editor(self, p, value) -> QWidget:
        if p.kind is bool:
            ed = QCheckBox()
            ed.setChecked(bool(value))
            return ed
        if p.choices:
            ed = QComboBox()
            for c in p.choices:
                ed.addItem(_text(c), c)
            i = ed.findData(value)
            ed.setCurrentIndex(max(i, 0))
            return ed
        ed = QLineEdit(_text(value))
        if p.optional:
            ed.setPlaceholderText("device's own setting")
        return ed

    def _read(self, p, ed):
        """The editor's value, or raises ValueError naming what is wrong."""
        if isinstance(ed, QCheckBox):
            return ed.isChecked()
        if isinstance(ed, QComboBox):
            return ed.currentData()
        text = ed.text().strip()
        if text == "" and p.optional:
            return None
        if p.kind in (int, float):
            try:
                v = float(text)
            except ValueError:
                raise ValueError(f"{self.name}.{p.name}: {text!r} is not a number "
                                 f"({p._allowed()})") from None
            if p.kind is int and math.isfinite(v) and v == int(v):
                return int(v)
            return v
        return text

    def set_values(self, vals: dict) -> None:
        for name, (_p, ed) in self.editors.items():
            if name not in vals:
                continue
            v = vals[name]
            if isinstance(ed, QCheckBox):
                ed.setChecked(bool(v))
            elif isinstance(ed, QComboBox):
                ed.setCurrentIndex(max(ed.findData(v), 0))
            elif not ed.hasFocus():
                ed.setText(_text(v))

    def changes(self) -> dict:
        """The values that differ from the device's (raises ValueError on bad text)."""
        cur = _values(self.device)
        out = {}
        for name, (p, ed) in self.editors.items():
            v = self._read(p, ed)
            if v != cur.get(name, p.default):
                out[name] = v
        return out

    # ---------------------------------------------------------------- actions
    def _say(self, text: str, ok: bool) -> None:
        self.last_reply = text
        self.result.setText(text)
        self.result.setStyleSheet("color: #1a7f37" if ok else "color: #c62828")

    def apply(self) -> bool:
        """Send the changed values; True when the device took them."""
        try:
            ch = self.changes()
        except ValueError as exc:
            self._say(f"refused: {exc}", False)
            return False
        if not ch:
            self._say("nothing changed", True)
            return True
        try:
            vals = self.acq.configure(self.name, ch)
        except Exception as exc:       # the driver's reason (InputError, ValueError) or the worker's
            self._say(f"refused: {getattr(exc, 'message', None) or exc}", False)
            self.set_values(_values(self.device))
            return False
        if isinstance(vals, dict):
            p = self.device.params
            if isinstance(p, dict):
                p.update(vals)
            self.set_values(vals)
        units = {n: p.unit for n, (p, _) in self.editors.items()}
        txt = ", ".join(f"{k} = {_text(v)}{(' ' + units[k]) if units.get(k) else ''}"
                        for k, v in ch.items())
        later = sorted(set(ch) & AT_CONNECT)
        self._say(f"applied: {txt}" + (f" ({', '.join(later)}: at the next connection — "
                                       "press Restart)" if later else ""), True)
        return True

    def command(self, action: str) -> bool:
        """Connect / disconnect / restart through the acquisition; the state shown
        follows the engine's reports."""
        try:
            r = self.acq.control(self.name, action)
        except Exception as exc:
            self._say(f"{action} failed: {exc}", False)
            return False
        back = (r or {}).get("restarted_twins") if isinstance(r, dict) else None
        self._say(f"{action} requested" + (f"; simulator started again for "
                                          f"{', '.join(back)}" if back else ""), True)
        self.enabled = action != "disconnect"
        self._buttons_for(self.enabled)
        return True

    def _buttons_for(self, enabled: bool) -> None:
        self.connect_button.setEnabled(not enabled)
        self.disconnect_button.setEnabled(enabled)

    def update_stats(self, c: dict) -> None:
        en = c.get("enabled")
        if isinstance(en, bool):
            self.enabled = en
        self._buttons_for(self.enabled)


def attach(panel, device, acq, kind: str, sim: bool) -> DeviceControl:
    """Give ``panel`` (a :class:`app.devicepanels.DevicePanel`) its device control."""
    ctl = DeviceControl(panel.name, kind, device, acq, sim)
    panel.attach_control(ctl)
    return ctl

