"""Session storage (Parquet + metadata), crash recovery and import. Never imports Qt.

Public API:
    open_session(path) -> Session         .samples (validated DataFrame), .metadata, .path, .session_id
    write_session(path, samples, metadata) -> Session   atomic (temp dir + rename)
    list_sessions(root) -> [Session]
    fit_mask(samples, metadata) -> bool array   rows outside settle intervals (for fitting)
    sessions.importers.import_files(paths, out, columns=..., current_A=..., current_from_name=...)
    sessions.live.LiveWriter / recover_session   crash-safe writing while acquiring
"""
from sessions.store import Session, SessionError, fit_mask, list_sessions, open_session, write_session  # noqa: F401

__all__ = ["Session", "SessionError", "fit_mask", "list_sessions", "open_session",
           "write_session"]
