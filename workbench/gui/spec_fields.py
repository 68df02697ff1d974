"""A kind chooser and one field per option, for the road and the control law: the window's
form of the `kind:key=value,...` specs that `workbench simulate --road/--control` take.

The widget builds the same spec text the CLI parses (`spec()`), so both go through one parser
(workbench.vehicle.parse_road / parse_control) and say the same about a bad value.
"""
from __future__ import annotations

from dataclasses import dataclass

from PySide6.QtCore import Signal
from PySide6.QtWidgets import (
    QComboBox,
    QDoubleSpinBox,
    QFormLayout,
    QLabel,
    QStackedWidget,
    QVBoxLayout,
    QWidget,
)


@dataclass(frozen=True)
class Field:
    key: str                     # the option's name in the spec
    label: str
    unit: str
    default: float
    low: float
    high: float
    decimals: int = 3
    choices: tuple[str, ...] = ()   # a choice instead of a number (written without key=)


ROAD_KINDS: dict[str, tuple[str, tuple[Field, ...]]] = {
    "bump": ("half-sine bump", (
        Field("height", "height", "m", 0.1, 0.001, 1.0), Field("length", "length", "m", 1.0, 0.05, 50.0),
        Field("speed", "speed", "m/s", 10.0, 0.5, 60.0, 1))),
    "haversine": ("haversine bump", (
        Field("height", "height", "m", 0.05, 0.001, 1.0), Field("length", "length", "m", 2.0, 0.05, 50.0),
        Field("speed", "speed", "m/s", 10.0, 0.5, 60.0, 1))),
    "pothole": ("pothole", (
        Field("depth", "depth", "m", 0.05, 0.001, 0.5), Field("length", "length", "m", 0.5, 0.05, 10.0),
        Field("speed", "speed", "m/s", 10.0, 0.5, 60.0, 1))),
    "iso8608": ("ISO 8608 random road", (
        Field("class", "road class", "", 0, 0, 0, choices=tuple("ABCDEFGH")),
        Field("speed", "speed", "m/s", 20.0, 0.5, 60.0, 1),
        Field("duration", "duration", "s", 10.0, 1.0, 600.0, 1))),
    "sweep": ("sine sweep", (
        Field("amp", "amplitude", "m", 0.01, 0.0001, 0.2, 4), Field("f0", "from", "Hz", 0.5, 0.05, 50.0, 2),
        Field("f1", "to", "Hz", 20.0, 0.1, 100.0, 2),
        Field("duration", "duration", "s", 20.0, 1.0, 600.0, 1))),
}

CONTROL_KINDS: dict[str, tuple[str, tuple[Field, ...]]] = {
    "constant": ("constant current", (Field("", "current", "A", 0.4, 0.0, 20.0, 3),)),
    "skyhook": ("skyhook", (Field("gain", "sky gain", "N·s/m", 4000.0, 0.0, 1e6, 0),)),
    "skyhook-onoff": ("skyhook on-off", ()),
    "groundhook": ("groundhook", (Field("gain", "ground gain", "N·s/m", 2000.0, 0.0, 1e6, 0),)),
    "groundhook-onoff": ("groundhook on-off", ()),
    "hybrid": ("hybrid sky/ground", (
        Field("sky", "sky gain", "N·s/m", 4000.0, 0.0, 1e6, 0),
        Field("ground", "ground gain", "N·s/m", 2000.0, 0.0, 1e6, 0),
        Field("alpha", "sky share α", "", 0.5, 0.0, 1.0, 2))),
}


class SpecFields(QWidget):
    """A combo of kinds and, below it, the selected kind's fields."""

    changed = Signal(str)          # the new spec text

    def __init__(self, kinds: dict[str, tuple[str, tuple[Field, ...]]], parent=None):
        super().__init__(parent)
        self.kinds = kinds
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.kind = QComboBox()
        for name, (label, _fields) in kinds.items():
            self.kind.addItem(label, name)
        layout.addWidget(self.kind)
        self.pages = QStackedWidget()
        self.editors: dict[str, dict[str, QWidget]] = {}
        for name, (_label, fields) in kinds.items():
            page = QWidget()
            form = QFormLayout(page)
            form.setContentsMargins(12, 0, 0, 0)
            editors = {}
            for f in fields:
                editors[f.key] = self._editor(f)
                form.addRow(f.label, editors[f.key])
            if not fields:
                form.addRow(QLabel("no settings"))
            self.editors[name] = editors
            self.pages.addWidget(page)
        layout.addWidget(self.pages)
        self.kind.currentIndexChanged.connect(self._kind_changed)

    def _editor(self, f: Field) -> QWidget:
        if f.choices:
            box = QComboBox()
            box.addItems(f.choices)
            box.setCurrentText("C" if "C" in f.choices else f.choices[0])
            box.currentIndexChanged.connect(lambda *_: self.changed.emit(self.spec()))
            return box
        spin = QDoubleSpinBox()
        spin.setRange(f.low, f.high)
        spin.setDecimals(f.decimals)
        spin.setValue(f.default)
        spin.setSingleStep(10 ** -f.decimals * 10 if f.decimals else 100.0)
        if f.unit:
            spin.setSuffix(f" {f.unit}")
        spin.valueChanged.connect(lambda *_: self.changed.emit(self.spec()))
        return spin

    def _kind_changed(self, index: int) -> None:
        self.pages.setCurrentIndex(index)
        self.changed.emit(self.spec())

    def set_kind(self, name: str) -> None:
        self.kind.setCurrentIndex(self.kind.findData(name))

    def field(self, key: str) -> QWidget:
        """The editor of option `key` of the selected kind."""
        return self.editors[self.kind.currentData()][key]

    def spec(self) -> str:
        """The `kind:key=value,...` text of the current choice."""
        name = self.kind.currentData()
        parts = []
        for key, editor in self.editors[name].items():
            if isinstance(editor, QComboBox):
                parts.append(editor.currentText())
            else:
                value = f"{editor.value():g}"
                parts.append(value if not key else f"{key}={value}")
        return name + (":" + ",".join(parts) if parts else "")
