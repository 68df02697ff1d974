"""Protocol editor: a table of steps (current, frequency, amplitude, duration or cycles, settle)
with load/save of the same TOML files `workbench acquire --protocol` reads. A step's other
keys (its test label, warm-up cycles, the peak velocity its frequency came from) are not
columns; each row keeps them, so that a protocol passes through the editor whole."""
from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QHeaderView,
    QLineEdit,
    QMessageBox,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from workbench.gui.signals import on_click
from workbench.protocol import Protocol, ProtocolError, Step, load_protocol, save_protocol, standard_protocol

# (header, Step field, display scale from SI); amplitude shown in mm
COLUMNS = (("I [A]", "current_A", 1.0), ("f [Hz]", "frequency_Hz", 1.0),
           ("ampl. [mm]", "amplitude_m", 1e3), ("duration [s]", "duration_s", 1.0),
           ("cycles", "cycles", 1.0), ("settle [s]", "settle_s", 1.0))
_SHOWN = {key for _, key, _ in COLUMNS}
#: a row's step as loaded, kept on its first cell: the keys that are not columns come from it
_STEP_ROLE = Qt.UserRole + 1


class ProtocolEditor(QWidget):
    changed = Signal()

    def __init__(self, protocol: Protocol | None = None, settings=None, parent=None):
        super().__init__(parent)
        self.settings = settings
        self.name = QLineEdit()
        self.rate = QDoubleSpinBox(decimals=0, minimum=1.0, maximum=100_000.0, singleStep=100.0,
                                   suffix=" Hz")
        self.ramp = QDoubleSpinBox(decimals=2, minimum=0.0, maximum=60.0, suffix=" s")
        self.table = QTableWidget(0, len(COLUMNS))
        self.table.setHorizontalHeaderLabels([c[0] for c in COLUMNS])
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.Stretch)
        self.table.verticalHeader().setDefaultSectionSize(22)
        self.table.itemChanged.connect(lambda *_: self.changed.emit())
        self._limits: dict[str, float] = {}
        self._description = ""

        buttons = QHBoxLayout()
        for text, slot in (("Add step", self.add_step), ("Remove", self.remove_steps),
                           ("Standard", lambda: self.set_protocol(standard_protocol())),
                           ("Load…", self.load_dialog), ("Save…", self.save_dialog)):
            b = QPushButton(text)
            on_click(b.clicked, slot)
            buttons.addWidget(b)
        form = QFormLayout()
        row = QHBoxLayout()
        row.addWidget(self.name, 2)
        row.addWidget(self.rate, 1)
        row.addWidget(self.ramp, 1)
        form.addRow("Name / rate / ramp", row)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addLayout(form)
        layout.addWidget(self.table)
        layout.addLayout(buttons)
        self.set_protocol(protocol or standard_protocol())

    # --- model <-> table --------------------------------------------------------------------------
    def set_protocol(self, protocol: Protocol) -> None:
        self.table.blockSignals(True)
        self.name.setText(protocol.name)
        self.rate.setValue(protocol.sample_rate_Hz)
        self.ramp.setValue(protocol.ramp_s)
        self._limits = dict(protocol.limits)
        self._description = protocol.description
        self.table.setRowCount(0)
        for step in protocol.steps:
            self._append_row(step)
        self.table.blockSignals(False)
        self.changed.emit()

    def _append_row(self, step: Step) -> None:
        r = self.table.rowCount()
        self.table.insertRow(r)
        for c, (_, key, scale) in enumerate(COLUMNS):
            v = getattr(step, key)
            self.table.setItem(r, c, QTableWidgetItem("" if v is None else f"{v * scale:g}"))
        self.table.item(r, 0).setData(_STEP_ROLE, step)

    @staticmethod
    def _with_hidden_keys(values: dict, original: Step | None) -> Step:
        """The row's step: its columns, and the other keys of the step it was loaded as. The
        peak velocity a frequency came from no longer holds once frequency or amplitude is
        edited."""
        if original is None:
            return Step(**values)
        hidden = {k: v for k, v in asdict(original).items() if k not in _SHOWN}
        step = Step(**values, **hidden)
        if (step.frequency_Hz, step.amplitude_m) != (original.frequency_Hz,
                                                     original.amplitude_m):
            step = replace(step, peak_velocity_m_s=None)
        return step

    def protocol(self) -> Protocol:
        """The protocol in the table; ProtocolError names the step and field that is wrong."""
        steps = []
        for r in range(self.table.rowCount()):
            values = {}
            for c, (header, key, scale) in enumerate(COLUMNS):
                item = self.table.item(r, c)
                text = item.text().strip() if item else ""
                if not text:
                    continue
                try:
                    values[key] = float(text) / scale
                except ValueError:
                    raise ProtocolError(f"step {r + 1}: {header} {text!r} is not a number") from None
            missing = [k for k in ("current_A", "frequency_Hz", "amplitude_m") if k not in values]
            if missing:
                raise ProtocolError(f"step {r + 1}: {', '.join(missing)} missing")
            first = self.table.item(r, 0)
            steps.append(self._with_hidden_keys(values, first.data(_STEP_ROLE) if first else None))
        return Protocol(steps=tuple(steps), name=self.name.text().strip() or "protocol",
                        description=self._description, sample_rate_Hz=self.rate.value(),
                        ramp_s=self.ramp.value(), limits=dict(self._limits))

    # --- actions --------------------------------------------------------------------------------
    def add_step(self) -> None:
        rows = self.table.rowCount()
        try:
            last = self.protocol().steps[-1] if rows else None
        except ProtocolError:
            last = None
        self._append_row(last or Step(0.0, 1.0, 0.01, duration_s=6.0, settle_s=1.0))
        self.changed.emit()

    def remove_steps(self) -> None:
        for r in sorted({i.row() for i in self.table.selectedIndexes()}, reverse=True):
            self.table.removeRow(r)
        self.changed.emit()

    def _folder(self) -> str:
        return str(self.settings.value("folders/protocols", "") if self.settings else "")

    def load_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Load protocol", self._folder(),
                                              "Protocols (*.toml)")
        if path:
            self.load(path)

    def load(self, path) -> None:
        try:
            self.set_protocol(load_protocol(path))
        except ProtocolError as exc:
            QMessageBox.warning(self, "Protocol", str(exc))
            return
        if self.settings is not None:
            self.settings.setValue("folders/protocols", str(Path(path).parent))

    def save_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save protocol", self._folder(),
                                              "Protocols (*.toml)")
        if path:
            self.save(path if path.endswith(".toml") else path + ".toml")

    def save(self, path) -> None:
        try:
            save_protocol(self.protocol(), path)
        except ProtocolError as exc:
            QMessageBox.warning(self, "Protocol", str(exc))
            return
        if self.settings is not None:
            self.settings.setValue("folders/protocols", str(Path(path).parent))
