"""calibra inspector: viser control panel and Rerun streaming (depends on calibra_engine)."""
