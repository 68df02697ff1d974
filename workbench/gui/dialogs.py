"""Small dialogs: the start-of-test form and the About box."""
from __future__ import annotations

import platform
from importlib import metadata

from PySide6.QtCore import Qt, qVersion
from PySide6.QtWidgets import (QDialog, QDialogButtonBox, QFormLayout, QLabel, QLineEdit,
                               QPlainTextEdit, QVBoxLayout)

ABOUT_PACKAGES = ("PySide6", "pyqtgraph", "numpy", "scipy", "lmfit", "numba", "nidaqmx")


class StartTestDialog(QDialog):
    """Operator, damper ID and notes, asked at the start of every test (last values kept in
    the settings, so a technician running a series only confirms)."""

    def __init__(self, settings=None, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Start test")
        self.settings = settings
        self.operator = QLineEdit(self._get("operator"))
        self.damper_id = QLineEdit(self._get("damper_id"))
        self.notes = QPlainTextEdit()
        self.notes.setPlaceholderText("conditions, oil temperature, anything unusual…")
        self.notes.setFixedHeight(80)
        form = QFormLayout()
        form.addRow("Operator", self.operator)
        form.addRow("Damper ID", self.damper_id)
        form.addRow("Notes", self.notes)
        buttons = QDialogButtonBox(QDialogButtonBox.Ok | QDialogButtonBox.Cancel)
        buttons.button(QDialogButtonBox.Ok).setText("Start")
        buttons.accepted.connect(self._accept)
        buttons.rejected.connect(self.reject)
        layout = QVBoxLayout(self)
        layout.addLayout(form)
        layout.addWidget(buttons)

    def _get(self, key: str) -> str:
        if self.settings is None:
            return ""
        return str(self.settings.value(f"start/{key}", "") or "")

    def _accept(self) -> None:
        if self.settings is not None:
            self.settings.setValue("start/operator", self.operator.text())
            self.settings.setValue("start/damper_id", self.damper_id.text())
        self.accept()

    def values(self) -> dict[str, str]:
        return {"operator": self.operator.text().strip(),
                "damper_id": self.damper_id.text().strip(),
                "notes": self.notes.toPlainText().strip()}


def versions() -> dict[str, str]:
    """Versions of Python, Qt and the packages that matter for a bug report."""
    from workbench import __version__

    out = {"workbench": __version__, "Python": platform.python_version(), "Qt": qVersion()}
    for name in ABOUT_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


class AboutDialog(QDialog):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.setWindowTitle("About the damper workbench")
        rows = "".join(f"<tr><td>{k}</td><td>&nbsp;{v}</td></tr>" for k, v in versions().items())
        label = QLabel(
            "<h3>MR damper workbench</h3>"
            "<p>Rig acquisition, model fitting, diagnosis of unmodelled effects and "
            "vehicle simulation for magnetorheological dampers.</p>"
            f"<table>{rows}</table>")
        label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        buttons = QDialogButtonBox(QDialogButtonBox.Close)
        buttons.rejected.connect(self.reject)
        buttons.accepted.connect(self.accept)
        layout = QVBoxLayout(self)
        layout.addWidget(label)
        layout.addWidget(buttons)
        self.label = label
