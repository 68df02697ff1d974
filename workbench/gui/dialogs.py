"""Small dialogs: the start-of-test form and the About box."""
from __future__ import annotations

import platform
from importlib import metadata

from PySide6.QtCore import Qt, qVersion
from PySide6.QtWidgets import (
    QDialog,
    QDialogButtonBox,
    QFormLayout,
    QLabel,
    QLineEdit,
    QPlainTextEdit,
    QVBoxLayout,
)

ABOUT_PACKAGES = ("PySide6", "pyqtgraph", "numpy", "scipy", "lmfit", "numba", "nidaqmx")
# distributions that provide the same import under another name
ALSO_DISTRIBUTED_AS = {"PySide6": ("PySide6-Essentials", "PySide6-Addons")}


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
        out[name] = "not installed"
        for dist in (name, *ALSO_DISTRIBUTED_AS.get(name, ())):
            try:
                version = metadata.version(dist)
            except metadata.PackageNotFoundError:
                continue
            out[name] = version if dist == name else f"{version} ({dist})"
            break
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


QUICK_START_HTML = """
<h3>Quick start: from a test to a ride-comfort figure</h3>
<ol>
<li><b>Get data.</b> <i>Rig</i> tab: choose the backend (the simulated rig needs no hardware),
edit or load a protocol, press <b>Start</b>. Safety limits are always armed; a breach sets the
coil current to 0 A and stops the shaker. Or <i>Sessions</i> tab: <b>Import files…</b> for CSV,
text or TDMS files from another rig.</li>
<li><b>Open it.</b> <i>Sessions</i> tab: select the session, <b>Open for fitting</b> (the Fit
tab opens with it).</li>
<li><b>Fit.</b> <i>Fit</i> tab: choose the current levels and the mode (per level or across
currents), press <b>Fit</b>. Compare measured and model force against time, displacement and
velocity; the parameter table warns about parameters the data do not determine.</li>
<li><b>Diagnose.</b> <i>Diagnose</i> tab: <b>Diagnose</b> ranks the physical effects the model
lacks by held-out error and ΔBIC and explains the verdict.</li>
<li><b>Add the effect.</b> Select it and press <b>Add effect</b>: the model is refitted with it,
and the error history shows whether the error fell.</li>
<li><b>Use the model.</b> <b>Use this model</b> saves it as a fit file and sends it to the
Fit and Simulator tabs.</li>
<li><b>Simulate.</b> <i>Simulator</i> tab: choose road and control, press <b>Run</b>: passive
against MR suspension, with ISO 2631 comfort figures.</li>
</ol>
<p>Every step has a command-line twin: <code>workbench acquire | import | fit | diagnose |
simulate</code> (<code>workbench --help</code>).</p>
"""


class QuickStartDialog(QDialog):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Quick start")
        self.label = QLabel(QUICK_START_HTML)
        self.label.setWordWrap(True)
        self.label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        buttons = QDialogButtonBox(QDialogButtonBox.Close)
        buttons.rejected.connect(self.reject)
        layout = QVBoxLayout(self)
        layout.addWidget(self.label)
        layout.addWidget(buttons)
        self.resize(620, 520)
