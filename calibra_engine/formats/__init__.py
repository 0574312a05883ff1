"""Format adapters: each turns one on-disk layout into an EpisodeBatch."""
