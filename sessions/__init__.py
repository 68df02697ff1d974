"""Session storage (Parquet + metadata), crash recovery and import. Never imports Qt."""
