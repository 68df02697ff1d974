"""Sessions tab: browse a sessions folder (remembered), read metadata, notes and events, import
files (the options of `workbench import`), recover an interrupted session, open one for fitting.
Everything that touches the disk at length runs off the GUI thread (workbench.gui.workers)."""
from __future__ import annotations

import html
from pathlib import Path

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QDialog,
    QDialogButtonBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QListWidget,
    QMessageBox,
    QPushButton,
    QSplitter,
    QTextBrowser,
    QTreeWidget,
    QTreeWidgetItem,
    QVBoxLayout,
    QWidget,
)

from sessions.summary import SEGMENT_COLUMNS, segment_row
from workbench.gui import workers
from workbench.gui.signals import on_click
from workbench.gui.state import AppState

QUIROZ_COLUMNS = "time_s,displacement_mm,velocity_mm_s,force_N"
COLUMNS = ("session", "status", "source", "segments", "operator", "damper", "created (UTC)")


def sessions_folder(settings) -> Path:
    """The sessions folder from the settings (default ~/workbench-sessions)."""
    value = settings.value("folders/sessions", "") if settings is not None else ""
    return Path(value) if value else Path.home() / "workbench-sessions"


def scan_folder(root: Path) -> list[tuple[Path, dict, bool]]:
    """(path, metadata, needs_recovery) of every session in `root`, oldest first."""
    from sessions.live import needs_recovery
    from sessions.store import list_sessions

    if not Path(root).is_dir():
        return []
    return [(s.path, s.metadata, needs_recovery(s.path)) for s in list_sessions(root)]


def load_for_fitting(path: Path):
    """Open a session and load (validate) its samples, so the GUI thread never waits on disk."""
    from sessions.store import open_session

    s = open_session(path)
    _ = s.samples
    return s


def describe_html(meta: dict, path: Path, live: bool) -> str:
    """Metadata, notes, segments and events of one session, as HTML for the details pane."""
    e = html.escape
    rows = [("path", str(path))] + [(k, meta.get(k)) for k in (
        "session_id", "status", "source", "operator", "damper_id", "created_utc",
        "sample_rate_Hz", "n_samples", "software_version")]
    out = [f"<h3>{e(str(meta.get('session_id', path.name)))}</h3>"]
    if live:
        out.append("<p style='color:#b71c1c'><b>Interrupted acquisition:</b> live segments are "
                   "present. Use <i>Recover</i> to restore every flushed sample.</p>")
    out.append("<table>" + "".join(f"<tr><td><b>{e(k)}</b></td><td>&nbsp;{e(str(v))}</td></tr>"
                                   for k, v in rows if v not in (None, "")) + "</table>")
    notes = meta.get("notes") or ""
    out.append(f"<p><b>Notes:</b> {e(notes) if notes else '<i>none</i>'}</p>")
    result = meta.get("result") or {}
    if result:
        out.append(f"<p><b>Result:</b> {e(str(result.get('status')))} — "
                   f"{e(str(result.get('message', '')))}</p>")
    segs = meta.get("segments") or []
    out.append(f"<p><b>Segments ({len(segs)})</b> — where each figure came from in brackets; "
               "transients are drawn grey and not scored</p><table cellspacing=4><tr>"
               + "".join(f"<th>{e(head)}</th>" for head, _ in SEGMENT_COLUMNS) + "</tr>")
    for s in segs:
        row = segment_row(s)
        out.append("<tr>" + "".join(f"<td>{e(row[key])}</td>" for _, key in SEGMENT_COLUMNS)
                   + "</tr>")
    out.append("</table>")
    events = [ev for ev in (meta.get("events") or []) if ev.get("kind") != "current_step"]
    out.append(f"<p><b>Events ({len(events)})</b></p><ul>")
    for ev in events:
        t = ev.get("time_s")
        colour = "#b71c1c" if str(ev.get("kind", "")).startswith(("limit_", "fault_")) else "#000"
        out.append(f"<li style='color:{colour}'>{'' if t is None else f'{t:.3f} s '}"
                   f"<b>{e(str(ev.get('kind')))}</b>: {e(str(ev.get('message', '')))}</li>")
    out.append("</ul>")
    return "".join(out)


class ImportDialog(QDialog):
    """The options of `workbench import`: files, output, columns, current, metadata."""

    def __init__(self, folder: Path, settings=None, files=(), parent=None):
        super().__init__(parent)
        self.setWindowTitle("Import measurement files")
        self.settings = settings
        self.files = QListWidget()
        self.files.addItems([str(f) for f in files])
        add = QPushButton("Add files…")
        on_click(add.clicked, self._add)
        clear = QPushButton("Clear")
        on_click(clear.clicked, self.files.clear)
        self.out_name = QLineEdit()
        self.out_name.setPlaceholderText("new session name inside " + str(folder))
        self.folder = folder
        self.columns = QLineEdit()
        self.columns.setPlaceholderText(f"headerless text only, e.g. {QUIROZ_COLUMNS}")
        self.current = QDoubleSpinBox(decimals=3, minimum=-1, maximum=20, value=-1,
                                      specialValueText="(from the file)", suffix=" A")
        self.current_from_name = QCheckBox("read the current from names like 10mm1Hz0x5A.txt")
        self.operator = QLineEdit()
        self.damper_id = QLineEdit()
        self.notes = QLineEdit()
        form = QFormLayout()
        row = QHBoxLayout()
        row.addWidget(add)
        row.addWidget(clear)
        row.addStretch(1)
        form.addRow("Files", self.files)
        form.addRow("", row)
        form.addRow("Session name", self.out_name)
        form.addRow("Columns", self.columns)
        form.addRow("Current", self.current)
        form.addRow("", self.current_from_name)
        form.addRow("Operator", self.operator)
        form.addRow("Damper ID", self.damper_id)
        form.addRow("Notes", self.notes)
        buttons = QDialogButtonBox(QDialogButtonBox.Ok | QDialogButtonBox.Cancel)
        buttons.button(QDialogButtonBox.Ok).setText("Import")
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        layout = QVBoxLayout(self)
        layout.addLayout(form)
        layout.addWidget(buttons)
        self.resize(640, 480)

    def _add(self):
        start = str(self.settings.value("folders/import", "") or "") if self.settings else ""
        paths, _ = QFileDialog.getOpenFileNames(self, "Measurement files", start,
                                                "Measurements (*.csv *.txt *.dat *.tdms);;All (*)")
        if paths:
            self.files.addItems(paths)
            if self.settings is not None:
                self.settings.setValue("folders/import", str(Path(paths[0]).parent))
            if not self.out_name.text():
                self.out_name.setText(Path(paths[0]).parent.name)
            if Path(paths[0]).suffix.lower() == ".txt" and not self.columns.text():
                self.columns.setText(QUIROZ_COLUMNS)
            self._tick_current_from_names()

    def _tick_current_from_names(self) -> None:
        """Read the current from the names when every file's name carries one."""
        from sessions.importers import conditions_from_name

        files = [self.files.item(i).text() for i in range(self.files.count())]
        if files and all("current_A" in conditions_from_name(Path(f)) for f in files):
            self.current_from_name.setChecked(True)

    def set_options(self, options: dict) -> None:
        """Fill the fields from earlier `options()` (the entries survive a failed import)."""
        self.files.clear()
        self.files.addItems([str(f) for f in options.get("paths", [])])
        self.out_name.setText(Path(options["out"]).name if options.get("out") else "")
        self.columns.setText(options.get("columns") or "")
        current = options.get("current_A")
        self.current.setValue(-1 if current is None else current)
        self.current_from_name.setChecked(bool(options.get("current_from_name")))
        meta = options.get("metadata") or {}
        self.operator.setText(meta.get("operator", ""))
        self.damper_id.setText(meta.get("damper_id", ""))
        self.notes.setText(meta.get("notes", ""))

    def options(self) -> dict:
        """Keyword arguments for `sessions.importers.import_files`."""
        files = [self.files.item(i).text() for i in range(self.files.count())]
        name = self.out_name.text().strip() or (Path(files[0]).parent.name if files else "import")
        return {"paths": files, "out": self.folder / name,
                "columns": self.columns.text().strip() or None,
                "current_A": None if self.current.value() < 0 else self.current.value(),
                "current_from_name": self.current_from_name.isChecked(),
                "metadata": {"operator": self.operator.text(), "damper_id": self.damper_id.text(),
                             "notes": self.notes.text()}}


def run_import(options: dict):
    from sessions.importers import import_files

    opts = dict(options)
    return import_files(opts.pop("paths"), opts.pop("out"), **opts)


class SessionsTab(QWidget):
    refreshed = Signal()
    job_finished = Signal(str)          # "import", "recover", "open" (for tests and scripts)
    opened_for_fitting = Signal(object)  # the session the user opened with "Open for fitting"

    def __init__(self, state: AppState, parent=None):
        super().__init__(parent)
        self.state = state
        self.settings = state.settings
        self._rows: list[tuple[Path, dict, bool]] = []
        self._jobs = []
        self._failed_import: dict | None = None
        self.folder_edit = QLineEdit(str(sessions_folder(self.settings)))
        self.folder_edit.returnPressed.connect(lambda: self.set_folder(self.folder_edit.text()))
        browse = QPushButton("Folder…")
        on_click(browse.clicked, self._browse)
        refresh = QPushButton("Refresh")
        on_click(refresh.clicked, self.refresh)
        top = QHBoxLayout()
        top.addWidget(QLabel("Sessions folder"))
        top.addWidget(self.folder_edit, 1)
        top.addWidget(browse)
        top.addWidget(refresh)

        self.tree = QTreeWidget()
        self.tree.setHeaderLabels(list(COLUMNS))
        self.tree.setRootIsDecorated(False)
        self.tree.setAlternatingRowColors(True)
        self.tree.header().setSectionResizeMode(QHeaderView.ResizeToContents)
        self.tree.currentItemChanged.connect(self._selected)
        self.tree.itemDoubleClicked.connect(lambda *_: self.open_selected())
        self.details = QTextBrowser()
        self.import_button = QPushButton("Import files…")
        on_click(self.import_button.clicked, self.import_dialog)
        self.recover_button = QPushButton("Recover")
        on_click(self.recover_button.clicked, self.recover_selected)
        self.open_button = QPushButton("Open for fitting")
        self.open_button.setStyleSheet("font-weight: bold;")
        on_click(self.open_button.clicked, self.open_selected)
        buttons = QHBoxLayout()
        for b in (self.import_button, self.recover_button, self.open_button):
            buttons.addWidget(b)
        buttons.addStretch(1)
        self.message = QLabel("")
        buttons.addWidget(self.message)

        split = QSplitter()
        split.addWidget(self.tree)
        split.addWidget(self.details)
        split.setStretchFactor(0, 2)
        split.setStretchFactor(1, 3)   # the details table needs the room
        layout = QVBoxLayout(self)
        layout.addLayout(top)
        layout.addWidget(split, 1)
        layout.addLayout(buttons)
        state.session_changed.connect(self._session_changed)
        self.refresh()

    # --- folder -----------------------------------------------------------------------------------
    def folder(self) -> Path:
        return sessions_folder(self.settings)

    def set_folder(self, path) -> None:
        self.settings.setValue("folders/sessions", str(Path(path)))
        self.folder_edit.setText(str(Path(path)))
        self.refresh()

    def _browse(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Sessions folder", str(self.folder()))
        if path:
            self.set_folder(path)

    def refresh(self, select: Path | None = None) -> None:
        """Re-read the folder (metadata only: fast) and optionally select one session."""
        current = select or self.selected_path()
        try:
            self._rows = scan_folder(self.folder())
        except OSError as exc:
            self._rows = []
            self.message.setText(str(exc))
        self.tree.clear()
        chosen = None
        for path, meta, live in self._rows:
            status = str(meta.get("status"))
            run = (meta.get("result") or {}).get("status")
            if run and run not in (status, "complete"):
                status += f" ({run})"              # e.g. complete (breach), complete (stopped)
            if live:
                status += " (needs recover)"
            item = QTreeWidgetItem([path.name, status, str(meta.get("source") or ""),
                                    str(len(meta.get("segments") or [])),
                                    str(meta.get("operator") or ""),
                                    str(meta.get("damper_id") or ""),
                                    str(meta.get("created_utc") or "")[:19]])
            item.setData(0, Qt.UserRole, str(path))
            if live:
                item.setForeground(1, Qt.red)
            self.tree.addTopLevelItem(item)
            if current is not None and Path(current).resolve() == path.resolve():
                chosen = item
        if chosen is not None:
            self.tree.setCurrentItem(chosen)
        elif self.tree.topLevelItemCount():
            self.tree.setCurrentItem(self.tree.topLevelItem(self.tree.topLevelItemCount() - 1))
        else:
            self.recover_button.setEnabled(False)
            self.open_button.setEnabled(False)
            self.details.setHtml(f"<p>No sessions in {html.escape(str(self.folder()))} yet. "
                                 "Run a test on the Rig tab, or import files.</p>")
        self.refreshed.emit()

    def session_names(self) -> list[str]:
        return [self.tree.topLevelItem(i).text(0) for i in range(self.tree.topLevelItemCount())]

    def selected_path(self) -> Path | None:
        item = self.tree.currentItem()
        return Path(item.data(0, Qt.UserRole)) if item is not None else None

    def select(self, path) -> None:
        self.refresh(select=Path(path))

    def _selected(self, item, _previous=None) -> None:
        if item is None:
            return
        path = Path(item.data(0, Qt.UserRole))
        for p, meta, live in self._rows:
            if p == path:
                self.details.setHtml(describe_html(meta, p, live))
                self.recover_button.setEnabled(live)
                self.open_button.setEnabled(not live)

    def _session_changed(self, session) -> None:
        if session is None:
            return
        if Path(session.path).parent.resolve() == self.folder().resolve():
            self.refresh(select=Path(session.path))

    # --- jobs ------------------------------------------------------------------------------------
    def _run(self, name: str, fn, *args, on_done) -> None:
        self.message.setText(f"{name}…")
        self.state.status.emit(f"{name}…")

        def done(result):
            self.message.setText("")
            on_done(result)
            self.job_finished.emit(name)

        def failed(msg):
            self.message.setText("")
            QMessageBox.warning(self, name.capitalize(), msg.split(": ", 1)[-1])
            self.state.status.emit(f"{name} failed: {msg}")
            self.job_finished.emit(name)

        self._jobs.append(workers.start(fn, *args, on_done=done, on_error=failed))

    def import_dialog(self, files=()) -> None:
        dialog = ImportDialog(self.folder(), self.settings, files, self)
        if self._failed_import is not None and not files:
            dialog.set_options(self._failed_import)
        elif files:
            dialog._tick_current_from_names()
        if dialog.exec() == QDialog.Accepted:
            self.import_files(dialog.options())

    def import_files(self, options: dict) -> None:
        """Import off the GUI thread; `options` as `ImportDialog.options()`."""
        if not options.get("paths"):
            QMessageBox.warning(self, "Import", "choose at least one file to import")
            return
        self.folder().mkdir(parents=True, exist_ok=True)

        def done(session):
            self._failed_import = None
            self.refresh(select=session.path)
            self.state.status.emit(f"imported {len(session.segments)} file(s) into {session.path}")

        self._failed_import = options        # kept for the next dialog until it succeeds
        self._run("import", run_import, options, on_done=done)

    def recover_selected(self) -> None:
        from sessions.live import recover_session

        path = self.selected_path()
        if path is None:
            return

        def done(session):
            self.refresh(select=session.path)
            self.state.status.emit(f"recovered {session.path}")

        self._run("recover", recover_session, path, on_done=done)

    def open_selected(self) -> None:
        path = self.selected_path()
        if path is not None:
            self.open_path(path)

    def open_path(self, path) -> None:
        """Open a session for fitting: samples loaded off-thread, then `state.set_session`."""
        def done(session):
            self.state.set_session(session)
            self.state.status.emit(f"opened {session.session_id} "
                                   f"({len(session.samples):,} samples) for fitting")
            self.opened_for_fitting.emit(session)

        self._run("open", load_for_fitting, Path(path), on_done=done)
