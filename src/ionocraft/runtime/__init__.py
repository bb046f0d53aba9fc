"""Running experiments: typed configs, atomic result stores, executors, progress."""
