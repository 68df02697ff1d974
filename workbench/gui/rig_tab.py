"""Rig tab: choose a backend, check channels (tare), edit the protocol, run it with live plots,
limit indicators and a progress bar. The run is `workbench.acquire.Acquisition` — the same loop
`workbench acquire` runs — on a `BackgroundAcquisition` thread.

Threading: the acquisition's subscriber runs on the worker thread. Blocks go straight into the
live plot's locked ring buffer and into a few plain attributes (progress, last values); the GUI
polls them with a 10 Hz timer. Only the rare events (step, limit, finished) cross as a queued
Qt signal, so a fast simulated run cannot flood the event loop.
"""
from __future__ import annotations

import datetime as _dt
import re
import time
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import (
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QMessageBox,
    QProgressBar,
    QPushButton,
    QScrollArea,
    QSpinBox,
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from drivers.base import Backend, Block, ChannelCalibration, DaqFault
from drivers.nidaq import driver_problem
from workbench.acquire import Acquisition, BackgroundAcquisition, effective_limits
from workbench.errors import UserError
from workbench.gui import workers
from workbench.gui.dialogs import StartTestDialog
from workbench.gui.live_plot import LivePlot
from workbench.gui.protocol_editor import ProtocolEditor
from workbench.gui.sessions_tab import load_for_fitting, sessions_folder
from workbench.gui.signals import on_click
from workbench.gui.state import AppState
from workbench.protocol import Protocol, ProtocolError
from workbench.safety import Limits

BACKENDS = (("sim", "Simulated rig"), ("nidaqmx", "NI cDAQ"), ("replay", "Replay a session"))
LIMIT_KINDS = (("stroke", "Stroke"), ("force", "Force"), ("current", "Current"),
               ("coil_temperature", "Coil temperature"), ("time", "Time"))
OK_STYLE = "QLabel { background: #d8f0d8; border: 1px solid #8c8; padding: 3px; }"
IDLE_STYLE = "QLabel { background: #eeeeee; border: 1px solid #bbb; padding: 3px; }"
RED_STYLE = ("QLabel { background: #e53935; color: white; font-weight: bold; "
             "border: 1px solid #900; padding: 3px; }")
TARE_S = 0.3


class CorrectedBackend(Backend):
    """Wraps a backend and applies the channel table's software correction
    value' = gain·value + zero (tare sets `zero`); everything else is delegated."""

    def __init__(self, inner: Backend, corrections: dict[str, tuple[float, float]]):
        super().__init__(inner.sample_rate_Hz)
        self.inner = inner
        self.corrections = {k: v for k, v in corrections.items() if v != (1.0, 0.0)}
        self.name = inner.name
        self.provides_velocity = inner.provides_velocity
        self.max_sample_rate_Hz = inner.max_sample_rate_Hz

    def rig_limits(self):
        return self.inner.rig_limits()

    def hardware_limits(self):
        return self.inner.hardware_limits()

    def configure(self):
        self.inner.configure()

    def start(self):
        self.inner.start()
        self.started = True

    def set_current(self, current_A):
        self.inner.set_current(current_A)

    def set_motion(self, f, a, ramp):
        self.inner.set_motion(f, a, ramp)

    def stop_motion(self):
        self.inner.stop_motion()

    def safe_state(self):
        self.inner.safe_state()

    def stop(self):
        self.inner.stop()
        self.started = False

    def close(self):
        self.inner.close()

    def describe(self):
        return self.inner.describe()

    def next_time(self, n):
        return self.inner.next_time(n)

    @property
    def samples_read(self):
        return self.inner.samples_read

    @samples_read.setter
    def samples_read(self, value):      # the base __init__ assigns it; the inner backend counts
        pass

    def read(self, n_samples: int, timeout_s: float = 10.0) -> Block:
        block = self.inner.read(n_samples, timeout_s)
        for key, (gain, zero) in self.corrections.items():
            if key in block.data:
                block.data[key] = gain * np.asarray(block.data[key]) + zero
        return block

    def channels(self) -> dict[str, ChannelCalibration]:
        out = self.inner.channels()
        for key, (gain, zero) in self.corrections.items():
            if key in out:
                out[key].extra = {**out[key].extra, "software_gain": gain, "software_zero": zero}
        return out


def session_dir_name(damper_id: str, backend: str, folder: Path) -> Path:
    """A new, unused directory name: `20261213-0812-MR-7` (or the backend's name)."""
    stem = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    tag = re.sub(r"[^A-Za-z0-9_.-]+", "_", damper_id or backend).strip("_") or backend
    path = folder / f"{stem}-{tag}"
    k = 2
    while path.exists():
        path = folder / f"{stem}-{tag}-{k}"
        k += 1
    return path


class RigTab(QWidget):
    acquisition_event = Signal(str, object)     # queued from the worker thread
    run_finished = Signal(object)               # AcquisitionResult (or None after an error)
    session_opened = Signal(object)             # the run's session, loaded and set in AppState

    def __init__(self, state: AppState, parent=None, *, backend: str = "sim"):
        super().__init__(parent)
        self.state = state
        self.settings = state.settings
        self.bg: BackgroundAcquisition | None = None
        self.backend: Backend | None = None          # the raw backend of the current run
        self.result = None
        self._progress = (0, 1)
        self._last: dict[str, float] = {}
        self._channel_cal: dict[str, ChannelCalibration] = {}
        self._tare_job = None
        self._open_job = None
        self._speed = 0.0
        self._wall0 = None
        self._effects_visible = False

        # --- backend ---------------------------------------------------------------------------
        self.backend_combo = QComboBox()
        for key, label in BACKENDS:
            self.backend_combo.addItem(label, key)
        self.pace = QComboBox()
        self.pace.addItem("real time", 1.0)
        self.pace.addItem("as fast as possible", 0.0)
        self.pace.addItem("20× real time", 20.0)
        self.rig_config = QLineEdit(str(self.settings.value("rig/rig_config", "") or ""))
        self.rig_config.setPlaceholderText("rig configuration TOML (see docs/results/rig.md)")
        self.replay_source = QLineEdit(str(self.settings.value("rig/replay_source", "") or ""))
        self.replay_source.setPlaceholderText("session directory to play back")
        browse_cfg = QPushButton("…")
        on_click(browse_cfg.clicked, self._browse_rig_config)
        browse_src = QPushButton("…")
        on_click(browse_src.clicked, self._browse_replay)
        self.effects = QLineEdit()
        self.effects.setPlaceholderText("hidden effect, e.g. thermal_fade:fade_per_kJ=0.05; …")
        self.seed = QSpinBox(minimum=0, maximum=1_000_000)
        self.backend_message = QLabel("")
        self.backend_message.setWordWrap(True)
        self.backend_message.setStyleSheet("color: #b71c1c;")
        bform = QFormLayout()
        bform.addRow("Backend", self.backend_combo)
        bform.addRow("Pace", self.pace)
        self._cfg_row = self._row(self.rig_config, browse_cfg)
        self._src_row = self._row(self.replay_source, browse_src)
        bform.addRow("Rig config", self._cfg_row)
        bform.addRow("Replay source", self._src_row)
        self._effects_row = self._row(self.effects, QLabel("seed"), self.seed)
        bform.addRow("Sim effects", self._effects_row)
        self._bform = bform
        bform.addRow(self.backend_message)
        backend_box = QGroupBox("Rig")
        backend_box.setLayout(bform)

        # --- channels --------------------------------------------------------------------------
        self.channel_table = QTableWidget(0, 8)
        self.channel_table.setHorizontalHeaderLabels(
            ["channel", "physical", "units", "sensitivity", "offset", "cal. date", "gain", "zero"])
        self.channel_table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeToContents)
        self.channel_table.horizontalHeader().setStretchLastSection(True)
        self.channel_table.verticalHeader().setVisible(False)
        self.channel_table.verticalHeader().setDefaultSectionSize(22)
        self.channel_table.setMaximumHeight(130)
        self.tare_button = QPushButton("Tare load cell")
        self.tare_button.setToolTip("read the unloaded rig for 0.3 s and zero the force channel")
        on_click(self.tare_button.clicked, self.tare)
        ch_layout = QVBoxLayout()
        ch_layout.addWidget(self.channel_table)
        ch_layout.addWidget(self.tare_button, alignment=Qt.AlignLeft)
        channel_box = QGroupBox("Channels and calibration (gain·value + zero is applied)")
        channel_box.setLayout(ch_layout)

        # --- limits ------------------------------------------------------------------------------
        d = Limits()
        self.limit_stroke = QDoubleSpinBox(decimals=1, minimum=0.1, maximum=500,
                                           value=d.stroke_m * 1e3, suffix=" mm")
        self.limit_force = QDoubleSpinBox(decimals=0, minimum=1, maximum=1e6, value=d.force_N,
                                          suffix=" N", singleStep=100)
        self.limit_current = QDoubleSpinBox(decimals=2, minimum=0.01, maximum=20,
                                            value=d.current_A, suffix=" A")
        self.limit_temp = QDoubleSpinBox(decimals=0, minimum=30, maximum=250,
                                         value=d.coil_temperature_C, suffix=" °C")
        self.limit_time = QDoubleSpinBox(decimals=0, minimum=1, maximum=7 * 24 * 3600.0,
                                         value=d.max_duration_s, suffix=" s", singleStep=60)
        lim_grid = QGridLayout()
        for k, (label, w) in enumerate((("stroke", self.limit_stroke), ("force", self.limit_force),
                                        ("current", self.limit_current),
                                        ("coil temp.", self.limit_temp), ("time", self.limit_time))):
            lim_grid.addWidget(QLabel(label), k // 3, 2 * (k % 3))
            lim_grid.addWidget(w, k // 3, 2 * (k % 3) + 1)
        limit_box = QGroupBox("Safety limits (may only tighten the rig's own; a protocol's "
                              "[limits] tighten further)")
        limit_box.setLayout(lim_grid)

        # --- protocol ----------------------------------------------------------------------------
        self.editor = ProtocolEditor(settings=self.settings)
        self.editor.changed.connect(self._protocol_changed)
        proto_box = QGroupBox("Protocol")
        pl = QVBoxLayout()
        pl.addWidget(self.editor)
        self.protocol_summary = QLabel("")
        pl.addWidget(self.protocol_summary)
        proto_box.setLayout(pl)

        left = QWidget()
        ll = QVBoxLayout(left)
        for w in (backend_box, channel_box, limit_box, proto_box):
            ll.addWidget(w)
        ll.addStretch(0)
        scroll = QScrollArea()
        scroll.setWidget(left)
        scroll.setWidgetResizable(True)
        scroll.setMinimumWidth(560)

        # --- run controls, indicators, plots -----------------------------------------------------
        self.start_button = QPushButton("Start")
        self.pause_button = QPushButton("Pause")
        self.abort_button = QPushButton("Abort")
        self.start_button.setStyleSheet("font-weight: bold;")
        on_click(self.start_button.clicked, lambda: self.start_acquisition())
        on_click(self.pause_button.clicked, self.toggle_pause)
        on_click(self.abort_button.clicked, self.abort)
        self.progress = QProgressBar()
        self.progress.setFormat("%p%  ")
        self.step_label = QLabel("idle")
        self.stop_reason = QLabel("")
        self.stop_reason.setWordWrap(True)
        controls = QHBoxLayout()
        for w in (self.start_button, self.pause_button, self.abort_button):
            controls.addWidget(w)
        controls.addWidget(self.progress, 1)
        controls.addWidget(self.step_label)
        self.indicators: dict[str, QLabel] = {}
        ind = QHBoxLayout()
        for kind, label in LIMIT_KINDS:
            lab = QLabel(label)
            lab.setAlignment(Qt.AlignCenter)
            lab.setStyleSheet(IDLE_STYLE)
            lab.setMinimumWidth(120)
            self.indicators[kind] = lab
            ind.addWidget(lab)
        self.plot = LivePlot()
        right = QWidget()
        rl = QVBoxLayout(right)
        rl.addLayout(controls)
        rl.addLayout(ind)
        rl.addWidget(self.stop_reason)
        rl.addWidget(self.plot, 1)

        split = QSplitter()
        split.addWidget(scroll)
        split.addWidget(right)
        split.setStretchFactor(1, 1)
        layout = QVBoxLayout(self)
        layout.addWidget(split)

        self.poll = QTimer(self)
        self.poll.setInterval(100)
        self.poll.timeout.connect(self._poll)
        self.acquisition_event.connect(self._on_event, Qt.QueuedConnection)
        self.backend_combo.currentIndexChanged.connect(self._backend_changed)
        i = self.backend_combo.findData(backend)
        self.backend_combo.setCurrentIndex(max(i, 0))
        self._backend_changed()
        self.set_effects_visible(False)
        self._set_running(False)
        self._protocol_changed()
        # load the simulator's compiled kernels now, off the GUI thread, rather than at Start
        self._warm_job = workers.start(warm_up_simulator, on_done=self._warm_done,
                                       on_error=self._warm_done)

    def _warm_done(self, *_):
        self._warm_job = None

    @staticmethod
    def _row(*widgets) -> QWidget:
        w = QWidget()
        h = QHBoxLayout(w)
        h.setContentsMargins(0, 0, 0, 0)
        for x in widgets:
            h.addWidget(x, 1 if isinstance(x, QLineEdit) else 0)
        return w

    # --- backend choice --------------------------------------------------------------------------
    def backend_key(self) -> str:
        return self.backend_combo.currentData()

    def set_backend(self, key: str) -> None:
        self.backend_combo.setCurrentIndex(max(self.backend_combo.findData(key), 0))

    def set_effects_visible(self, visible: bool) -> None:
        """The simulator's hidden-effect chooser (demos and tests), off by default."""
        self._bform.setRowVisible(self._effects_row, visible and self.backend_key() == "sim")
        self._effects_visible = visible

    def _browse_rig_config(self):
        path, _ = QFileDialog.getOpenFileName(self, "Rig configuration", self.rig_config.text(),
                                              "TOML (*.toml)")
        if path:
            self.rig_config.setText(path)
            self._backend_changed()

    def _browse_replay(self):
        path = QFileDialog.getExistingDirectory(self, "Session to replay",
                                                str(sessions_folder(self.settings)))
        if path:
            self.replay_source.setText(path)
            self._backend_changed()

    def _backend_changed(self, *_):
        key = self.backend_key()
        self._bform.setRowVisible(self._cfg_row, key == "nidaqmx")
        self._bform.setRowVisible(self._src_row, key == "replay")
        self._bform.setRowVisible(self.pace, key != "nidaqmx")
        self._bform.setRowVisible(self._effects_row,
                                  key == "sim" and getattr(self, "_effects_visible", False))
        self.backend_message.setText("")
        if key == "nidaqmx":
            msg = driver_problem()
            if msg:
                self.backend_message.setText(msg)
        self._fill_channels()

    def _fill_channels(self) -> None:
        try:
            chans = self._make_raw_backend(probe=True).channels()
        except (UserError, DaqFault, ProtocolError) as exc:
            chans = {}
            if not self.backend_message.text():
                self.backend_message.setText(str(exc))
        self._channel_cal = chans
        t = self.channel_table
        t.setRowCount(0)
        for name, c in chans.items():
            r = t.rowCount()
            t.insertRow(r)
            cells = [name, c.physical, c.units, f"{c.sensitivity:g}", f"{c.offset:g}",
                     c.calibration_date or "—", "1", "0"]
            for col, text in enumerate(cells):
                item = QTableWidgetItem(text)
                if col < 6:
                    item.setFlags(item.flags() & ~Qt.ItemIsEditable)
                t.setItem(r, col, item)

    def corrections(self) -> dict[str, tuple[float, float]]:
        out = {}
        for r in range(self.channel_table.rowCount()):
            name = self.channel_table.item(r, 0).text()
            try:
                gain = float(self.channel_table.item(r, 6).text())
                zero = float(self.channel_table.item(r, 7).text())
            except ValueError:
                raise UserError(f"channel {name}: gain and zero must be numbers") from None
            out[name] = (gain, zero)
        return out

    def _set_zero(self, channel: str, zero: float) -> None:
        for r in range(self.channel_table.rowCount()):
            if self.channel_table.item(r, 0).text() == channel:
                self.channel_table.item(r, 7).setText(f"{zero:.6g}")

    def _make_raw_backend(self, protocol: Protocol | None = None, *, probe: bool = False):
        """The backend the user chose (the same constructors `workbench acquire` uses)."""
        from workbench.backends import make_backend, parse_effects

        key = self.backend_key()
        effects = {}
        if key == "sim" and (self._effects_visible or not probe):
            effects = parse_effects(self.effects.text().split(";"))
        return make_backend(key, sample_rate_Hz=protocol.sample_rate_Hz if protocol else 1000.0,
                            realtime=self.pace.currentData() == 1.0, effects=effects,
                            seed=self.seed.value(), source=self.replay_source.text().strip(),
                            speed=self.pace.currentData(), rig_config=self.rig_config.text().strip(),
                            probe=probe)

    # --- tare ------------------------------------------------------------------------------------
    def tare(self) -> None:
        if self.bg is not None or self._tare_job is not None:
            return
        try:
            backend = self._make_raw_backend(self._protocol_or_none())
        except UserError as exc:
            QMessageBox.warning(self, "Tare", str(exc))
            return
        self.tare_button.setEnabled(False)
        self.state.status.emit("taring the load cell…")
        self._tare_job = workers.start(read_at_rest, backend, TARE_S, on_done=self._tare_done,
                                       on_error=self._tare_failed)

    def _tare_done(self, means: dict[str, float]) -> None:
        self._tare_job = None
        self.tare_button.setEnabled(True)
        gain = self.corrections().get("force_N", (1.0, 0.0))[0]
        if "force_N" in means:
            self._set_zero("force_N", -gain * means["force_N"])
            self.state.status.emit(f"load cell tared: {means['force_N']:.2f} N at rest → 0 N")

    def _tare_failed(self, message: str) -> None:
        self._tare_job = None
        self.tare_button.setEnabled(True)
        self.backend_message.setText(message.split(": ", 1)[-1])
        self.state.status.emit(f"tare failed: {message}")

    # --- run -------------------------------------------------------------------------------------
    def _protocol_or_none(self) -> Protocol | None:
        try:
            return self.editor.protocol()
        except ProtocolError:
            return None

    def _protocol_changed(self) -> None:
        try:
            p = self.editor.protocol()
        except ProtocolError as exc:
            self.protocol_summary.setText(f"<span style='color:#b71c1c'>{exc}</span>")
            return
        self.protocol_summary.setText(f"{len(p.steps)} steps, {p.total_s:.0f} s "
                                      f"({p.recorded_s:.0f} s recorded), {p.n_samples():,} samples")

    def limits(self) -> dict[str, float]:
        """The operator's limits (SI); they may only tighten the rig's ceiling."""
        return {"stroke_m": self.limit_stroke.value() * 1e-3,
                "force_N": self.limit_force.value(),
                "current_A": self.limit_current.value(),
                "coil_temperature_C": self.limit_temp.value(),
                "max_duration_s": self.limit_time.value()}

    def start_acquisition(self, form: dict[str, str] | None = None) -> bool:
        """Start a run; `form` (operator, damper_id, notes) skips the start-of-test dialog."""
        if self.bg is not None:
            return False
        try:
            protocol = self.editor.protocol()
            if self.backend_key() == "replay":        # as the CLI: the recording's own steps
                from workbench.backends import protocol_from_session

                raw = self._make_raw_backend()
                protocol = protocol_from_session(raw.session)
            else:
                raw = self._make_raw_backend(protocol)
            backend = CorrectedBackend(raw, self.corrections())
            # refused here, before the start dialog, the folder and any motion
            limits_in_use = effective_limits(backend, protocol, self.limits())
        except (UserError, ProtocolError) as exc:
            QMessageBox.warning(self, "Cannot start", str(exc))
            return False
        if form is None:
            dialog = StartTestDialog(self.settings, self)
            if dialog.exec() != StartTestDialog.Accepted:
                return False
            form = dialog.values()
        folder = sessions_folder(self.settings)
        folder.mkdir(parents=True, exist_ok=True)
        out = session_dir_name(form.get("damper_id", ""), raw.name, folder)
        acq = Acquisition(backend, protocol, out, operator=form.get("operator", ""),
                          damper_id=form.get("damper_id", ""), notes=form.get("notes", ""),
                          limits=self.limits())
        acq.subscribe(self._on_worker_event)
        # a fast simulated run paced by sleeping between blocks: the GUI thread then gets the
        # interpreter and the CPU between blocks (a free-running one competes for both)
        speed = self.pace.currentData() if raw.name == "sim" else 0.0
        self._speed = speed if speed > 1.0 else 0.0
        self._wall0 = None
        self.backend = raw
        self.result = None
        self._limits_in_use = limits_in_use
        self._progress = (0, protocol.n_samples())
        self._last = {}
        self.plot.clear()
        self.stop_reason.setText("")
        self.stop_reason.setStyleSheet("")
        for lab in self.indicators.values():
            lab.setStyleSheet(OK_STYLE)
        self.progress.setValue(0)
        self.step_label.setText("starting…")
        self.bg = BackgroundAcquisition(acq).start()
        self._set_running(True)
        self.poll.start()
        self.state.status.emit(f"acquiring {protocol.name} on the {raw.name} rig into {out}")
        return True

    def toggle_pause(self) -> None:
        if self.bg is None:
            return
        if self.bg._pause.is_set():
            self.bg.resume()
            self.pause_button.setText("Pause")
            self.state.status.emit("resumed")
        else:
            self.bg.pause()
            self.pause_button.setText("Resume")
            self.state.status.emit("pausing at the end of this step (the rig then goes safe)")

    def abort(self) -> None:
        if self.bg is not None:
            self.bg.stop()
            self.step_label.setText("stopping…")

    def is_running(self) -> bool:
        return self.bg is not None

    def _set_running(self, running: bool) -> None:
        self.start_button.setEnabled(not running)
        self.pause_button.setEnabled(running)
        self.abort_button.setEnabled(running)
        self.backend_combo.setEnabled(not running)
        self.tare_button.setEnabled(not running)
        self.editor.setEnabled(not running)
        if not running:
            self.pause_button.setText("Pause")

    # worker thread: cheap bookkeeping only
    def _on_worker_event(self, kind: str, payload) -> None:
        if kind == "block" and self._speed:
            now = time.monotonic()
            if self._wall0 is None:
                self._wall0 = now - float(payload["time_s"][-1]) / self._speed
            delay = self._wall0 + float(payload["time_s"][-1]) / self._speed - now
            if delay > 0:
                time.sleep(delay)
        if kind == "block":
            self.plot.append(payload["time_s"], payload["data"])
            self._progress = (payload["recorded"], payload["total"])
            data = payload["data"]
            last = {k: float(np.max(np.abs(v))) for k, v in data.items() if len(v)}
            last["coil_temperature_C"] = float(payload["coil_temperature_C"])
            last["time_s"] = float(payload["time_s"][-1]) if len(payload["time_s"]) else 0.0
            self._last = last
        else:
            self.acquisition_event.emit(kind, dict(payload))

    def _on_event(self, kind: str, payload: dict) -> None:
        if kind == "step":
            self.step_label.setText(f"step {payload['index'] + 1}/{payload['n_steps']}: "
                                    f"{payload['current_A']:g} A, {payload['frequency_Hz']:g} Hz")
        elif kind == "paused":
            self.step_label.setText("paused (rig safe)")
        elif kind == "event" and str(payload.get("kind", "")).startswith(("limit_", "fault_")):
            self.state.status.emit(payload.get("message", ""))

    def _update_indicators(self) -> None:
        lim = getattr(self, "_limits_in_use", Limits())
        v = self._last
        if not v:
            return
        texts = {
            "stroke": f"stroke {v.get('displacement_m', 0) * 1e3:.1f} / {lim.stroke_m * 1e3:.0f} mm",
            "force": f"force {v.get('force_N', 0) / 1e3:.2f} / {lim.force_N / 1e3:.2f} kN",
            "current": f"current {v.get('current_A', 0):.2f} / {lim.current_A:.2f} A",
            "coil_temperature": (f"coil {v.get('coil_temperature_C', 0):.0f} / "
                                 f"{lim.coil_temperature_C:.0f} °C"),
            "time": f"time {v.get('time_s', 0):.0f} / {lim.max_duration_s:.0f} s",
        }
        for kind, text in texts.items():
            self.indicators[kind].setText(text)

    def _poll(self) -> None:
        done, total = self._progress
        self.progress.setMaximum(max(total, 1))
        self.progress.setValue(min(done, total))
        self._update_indicators()
        if self.bg is not None and not self.bg.thread.is_alive():
            self._finish()

    def _finish(self) -> None:
        bg, self.bg = self.bg, None
        self.poll.stop()
        self._set_running(False)
        self.plot.redraw()
        result, error = bg.result, bg.error
        self.result = result
        if error is not None:
            self.stop_reason.setText(f"acquisition failed: {type(error).__name__}: {error}; "
                                     f"the rig was put in its safe state")
            self.stop_reason.setStyleSheet(RED_STYLE)
            self.step_label.setText("failed")
            self.state.status.emit(self.stop_reason.text())
            self.run_finished.emit(None)
            return
        self.step_label.setText(result.status)
        if result.status == "breach" and result.breach is not None:
            lab = self.indicators.get(result.breach.kind)
            if lab is not None:
                lab.setStyleSheet(RED_STYLE)
                lab.setToolTip(result.breach.message)
            self.stop_reason.setText(f"Stopped for safety: {result.breach.message}. "
                                     f"Current set to 0 A, shaker stopped.")
            self.stop_reason.setStyleSheet(RED_STYLE)
        elif result.status in ("fault", "interrupted"):
            self.stop_reason.setText(f"Stopped: {result.message}. The rig was put in its safe state.")
            self.stop_reason.setStyleSheet(RED_STYLE)
        else:
            self.stop_reason.setText(f"Run {result.status}: {result.message}, "
                                     f"{result.samples:,} samples recorded.")
            self.stop_reason.setStyleSheet("color: #1b5e20;")
        if result.status == "complete":
            self.progress.setValue(self.progress.maximum())
        self.state.status.emit(self.stop_reason.text())
        if result.session is not None:
            # samples are loaded off the GUI thread before the other tabs see the session
            self._open_job = workers.start(load_for_fitting, result.session.path,
                                           on_done=self._opened, on_error=self._open_failed)
        self.run_finished.emit(result)

    def _opened(self, session) -> None:
        self._open_job = None
        self.state.set_session(session)
        self.session_opened.emit(session)

    def _open_failed(self, message: str) -> None:
        self._open_job = None
        self.stop_reason.setText(f"{self.stop_reason.text()} The session could not be opened: "
                                 f"{message}")

    def shutdown(self, timeout_s: float = 5.0) -> None:
        """Stop a running acquisition (window closing): the loop makes the rig safe."""
        if self.bg is not None:
            self.bg.stop()
            self.bg.thread.join(timeout_s)
            self._finish()


def warm_up_simulator() -> None:
    """Compile/load the simulated rig's kernels (numba cache) once per process."""
    from drivers.simbackend import SimBackend

    SimBackend(1000.0).configure()


def read_at_rest(backend: Backend, seconds: float) -> dict[str, float]:
    """Mean of every channel over `seconds` with the coil off and the shaker stopped."""
    try:
        backend.configure()
        backend.safe_state()
        backend.start()
        block = backend.read(max(2, int(round(seconds * backend.sample_rate_Hz))))
        return {k: float(np.mean(v)) for k, v in block.data.items()}
    finally:
        backend.safe_state()
        try:
            backend.stop()
        finally:
            backend.close()


