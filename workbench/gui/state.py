"""What the tabs share: the open session, the current fit and diagnosis, and the settings.

Tabs never talk to each other directly; they set and observe this state.
"""
from __future__ import annotations

from PySide6.QtCore import QObject, QSettings, Signal


class AppState(QObject):
    session_changed = Signal(object)      # sessions.Session or None
    fit_changed = Signal(object)          # fits.estimation.fit.FitResult or None
    fit_file_changed = Signal(object)     # pathlib.Path of a saved fit JSON, or None
    diagnosis_changed = Signal(object)    # fits.diagnosis.ranking result / session object, or None
    status = Signal(str)                  # one-line messages for the status bar

    def __init__(self, settings: QSettings | None = None, parent: QObject | None = None):
        super().__init__(parent)
        self.settings = settings or QSettings("damper-workbench", "workbench")
        self._session = None
        self._fit = None
        self._fit_file = None
        self._diagnosis = None

    @property
    def session(self):
        return self._session

    def set_session(self, session) -> None:
        self._session = session
        if session is not None:
            self.remember_recent(str(session.path))
        self.session_changed.emit(session)

    @property
    def fit(self):
        return self._fit

    def set_fit(self, fit) -> None:
        self._fit = fit
        self.fit_changed.emit(fit)

    @property
    def fit_file(self):
        return self._fit_file

    def set_fit_file(self, path) -> None:
        self._fit_file = path
        self.fit_file_changed.emit(path)

    @property
    def diagnosis(self):
        return self._diagnosis

    def set_diagnosis(self, diagnosis) -> None:
        self._diagnosis = diagnosis
        self.diagnosis_changed.emit(diagnosis)

    def recent_sessions(self) -> list[str]:
        value = self.settings.value("recent_sessions", [])
        return [value] if isinstance(value, str) else list(value or [])

    def remember_recent(self, path: str, keep: int = 8) -> None:
        recent = [p for p in self.recent_sessions() if p != path]
        self.settings.setValue("recent_sessions", [path] + recent[: keep - 1])
