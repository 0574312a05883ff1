"""Format adapters: each turns one on-disk layout into an EpisodeBatch."""

from calibra_engine.formats.detect import detect_format, load_dataset

__all__ = ["detect_format", "load_dataset"]
