"""What every room of the converters shares: `SourceEpisode` (the readers' output, the writer's input), the
enriched dataset's schema, the one-line errors, and small helpers (atomic JSON, threads working ahead, machine
failures, a native library's console chatter)."""
