"""Session storage (Parquet + metadata), crash recovery and import. Never imports Qt.

Public API:
    open_session(path) -> Session         .samples (validated DataFrame), .metadata, .path, .session_id
    write_session(path, samples, metadata) -> Session   atomic (temp dir + rename)
    list_sessions(root) -> [Session]
    fit_mask(samples, metadata) -> bool array   rows scored (outside settle and transients)
    sessions.importers.import_files(paths, out, columns=..., current_A=..., current_from_name=...)
    sessions.live.LiveWriter / recover_session   crash-safe writing while acquiring
"""
__all__ = ["Session", "SessionError", "fit_mask", "list_sessions", "open_session",
           "write_session"]


def __getattr__(name: str):
    # loaded on first use: `sessions.version` (read by every command, the window's start-up
    # among them) must not pull in pandas
    if name in __all__:
        from sessions import store
        return getattr(store, name)
    raise AttributeError(f"module 'sessions' has no attribute {name!r}")
